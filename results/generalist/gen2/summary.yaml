steps: 100000
episodes: 2301
best_success_rate_100: 0.89
wall_s: 3307.9
steps_per_s: 30.2
successes_last_100: 82
