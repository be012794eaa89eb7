steps: 125000
episodes: 3316
best_return: 193.44984516501427
wall_s: 1169.5
steps_per_s: 106.9
successes_last_100: 77
