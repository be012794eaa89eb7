steps: 200000
episodes: 4861
best_return: 206.6178829818964
wall_s: 3452.0
steps_per_s: 57.9
successes_last_100: 68
