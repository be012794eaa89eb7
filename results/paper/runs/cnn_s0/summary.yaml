steps: 125000
episodes: 2622
best_return: 201.111851811409
wall_s: 2820.0
steps_per_s: 44.3
successes_last_100: 96
