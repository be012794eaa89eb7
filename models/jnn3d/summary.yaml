steps: 125000
episodes: 4652
best_return: 193.82913081347942
wall_s: 2097.5
steps_per_s: 59.6
successes_last_100: 0
