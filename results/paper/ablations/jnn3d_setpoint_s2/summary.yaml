steps: 125000
episodes: 3132
best_return: 205.00488603115082
wall_s: 1829.9
steps_per_s: 68.3
successes_last_100: 31
