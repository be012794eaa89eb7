steps: 100000
episodes: 2180
best_success_rate_100: 0.89
wall_s: 2317.1
steps_per_s: 43.2
successes_last_100: 76
