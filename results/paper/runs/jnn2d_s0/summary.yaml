steps: 125000
episodes: 2650
best_return: 201.1547348499298
wall_s: 3048.2
steps_per_s: 41.0
successes_last_100: 99
