steps: 125000
episodes: 2353
best_return: 199.7427567243576
wall_s: 3038.5
steps_per_s: 41.1
successes_last_100: 94
