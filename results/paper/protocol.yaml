seeds:
- 0
- 1
- 2
total_steps: 125000
episodes: 100
nets:
- cnn
- jnn2d
- jnn3d
learning_starts: 1000
epsilon_anneal_steps: 50000
checkpoint_every: 25000
seeding: 1
beyond_paper:
  jnn3d:
    observe_setpoint: true
    observe_bearing: true
    n_step: 3
