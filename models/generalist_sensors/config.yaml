mission: missions/D1.yaml
task:
  state: jnn3d
  actions: horizontal
  frame_stack: 4
  observe_setpoint: false
  observe_bearing: true
tasks:
  worlds: procedural:0-999
  distance_m:
  - 20.0
  - 150.0
  fence_margin_m: 5.0
randomise:
  stereo_share: 0.5
  baseline_m:
  - 0.05
  - 0.12
  gnss_share: 0.5
  gnss_horizontal_std_m:
  - 0.0
  - 0.5
  gnss_bias_std_m:
  - 0.0
  - 2.0
  gnss_outage_rate_per_min:
  - 0.0
  - 1.0
  traffic_share: 0.5
  cars:
  - 0
  - 12
  people:
  - 0
  - 20
validation: null
seed: 0
total_steps: 100000
learning_starts: 1000
epsilon_start: 1.0
epsilon_end: 0.1
epsilon_anneal_steps: 50000
batch_size: 32
replay_size: 100000
gamma: 0.99
tau: 0.01
learning_rate: 0.00025
num_envs: 8
n_step: 3
dueling: false
torch_threads: 1
checkpoint_every: 25000
seeding: 2
