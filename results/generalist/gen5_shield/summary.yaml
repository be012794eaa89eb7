steps: 100000
episodes: 1708
best_success_rate_100: 0.99
wall_s: 1980.6
steps_per_s: 50.5
successes_last_100: 92
