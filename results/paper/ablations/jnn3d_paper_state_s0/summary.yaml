steps: 125000
episodes: 4652
best_return: 193.82913081347942
wall_s: 1222.0
steps_per_s: 102.3
successes_last_100: 0
