steps: 125000
episodes: 3195
best_return: 200.18476137518883
wall_s: 1197.0
steps_per_s: 104.4
successes_last_100: 29
