steps: 100000
episodes: 2239
best_success_rate_100: 0.94
wall_s: 3294.3
steps_per_s: 30.4
successes_last_100: 80
