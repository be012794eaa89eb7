steps: 100000
episodes: 1665
best_success_rate_100: 0.94
wall_s: 1649.8
steps_per_s: 60.6
successes_last_100: 92
