steps: 125000
episodes: 2765
best_return: 182.0085595920682
wall_s: 1220.7
steps_per_s: 102.4
successes_last_100: 55
