steps: 125000
episodes: 2574
best_return: 200.71809875965118
wall_s: 2800.5
steps_per_s: 44.6
successes_last_100: 94
