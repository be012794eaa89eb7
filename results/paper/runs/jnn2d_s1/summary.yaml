steps: 125000
episodes: 2675
best_return: 201.26649615168571
wall_s: 3140.8
steps_per_s: 39.8
successes_last_100: 95
