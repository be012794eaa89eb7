steps: 100000
episodes: 2519
best_success_rate_100: 0.98
wall_s: 4123.9
steps_per_s: 24.2
successes_last_100: 89
