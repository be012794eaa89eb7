steps: 125000
episodes: 3106
best_return: 205.6597969532013
wall_s: 2156.6
steps_per_s: 58.0
successes_last_100: 54
