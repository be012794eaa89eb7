steps: 100000
episodes: 2355
best_validation_success_rate: 0.94
wall_s: 4779.2
steps_per_s: 20.9
successes_last_100: 89
