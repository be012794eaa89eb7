steps: 125000
episodes: 3274
best_return: 204.96041551232338
wall_s: 2182.3
steps_per_s: 57.3
successes_last_100: 15
