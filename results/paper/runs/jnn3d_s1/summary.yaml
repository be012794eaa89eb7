steps: 125000
episodes: 3078
best_return: 196.06696616113186
wall_s: 1186.1
steps_per_s: 105.4
successes_last_100: 42
