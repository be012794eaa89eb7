steps: 100000
episodes: 2507
best_success_rate_100: 0.97
wall_s: 4026.8
steps_per_s: 24.8
successes_last_100: 92
