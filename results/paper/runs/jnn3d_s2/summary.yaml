steps: 125000
episodes: 3229
best_return: 193.45277944207191
wall_s: 1209.6
steps_per_s: 103.3
successes_last_100: 66
