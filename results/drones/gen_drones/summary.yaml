steps: 60000
episodes: 1252
best_validation_success_rate: 0.87
wall_s: 970.4
steps_per_s: 61.8
successes_last_100: 87
