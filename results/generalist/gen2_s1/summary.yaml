steps: 100000
episodes: 2294
best_success_rate_100: 0.91
wall_s: 4064.5
steps_per_s: 24.6
successes_last_100: 89
