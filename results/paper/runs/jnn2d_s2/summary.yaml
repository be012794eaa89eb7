steps: 125000
episodes: 2670
best_return: 201.28674846887589
wall_s: 2616.9
steps_per_s: 47.8
successes_last_100: 98
