steps: 125000
episodes: 3728
best_return: 205.92771108448505
wall_s: 1204.2
steps_per_s: 103.8
successes_last_100: 53
