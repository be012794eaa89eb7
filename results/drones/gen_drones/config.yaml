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
  stereo_share: 0.0
  baseline_m:
  - 0.05
  - 0.12
  gnss_share: 0.0
  gnss_horizontal_std_m:
  - 0.0
  - 0.5
  gnss_bias_std_m:
  - 0.0
  - 2.0
  gnss_outage_rate_per_min:
  - 0.0
  - 1.0
  traffic_share: 0.75
  cars:
  - 0
  - 12
  people:
  - 0
  - 20
  drones:
  - 2
  - 8
validation:
  worlds: procedural:5000-5049
  addresses_per_world: 2
  seed: 0
  every_steps: 10000
  sensors: missions/sensors/drones.yaml
init: models/generalist/last.pt
seed: 0
total_steps: 60000
learning_starts: 2000
epsilon_start: 0.2
epsilon_end: 0.05
epsilon_anneal_steps: 25000
batch_size: 32
replay_size: 100000
gamma: 0.99
tau: 0.01
learning_rate: 0.0001
num_envs: 8
n_step: 3
dueling: false
collision_prevention: true
torch_threads: 1
checkpoint_every: 20000
seeding: 2
