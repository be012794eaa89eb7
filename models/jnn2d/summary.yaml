steps: 125000
episodes: 2650
best_return: 201.1547348499298
wall_s: 2931.6
steps_per_s: 42.6
successes_last_100: 99
