steps: 100000
episodes: 2408
best_validation_success_rate: 0.92
wall_s: 4797.6
steps_per_s: 20.8
successes_last_100: 80
