steps: 125000
episodes: 3065
best_return: 194.56105993688107
wall_s: 1179.6
steps_per_s: 106.0
successes_last_100: 86
