# A fine-tune of the shipped generalist (models/generalist/last.pt) among other drones (issue 32):
# python -m agent.train --config results/drones/train_drones.yaml --out results/drones/gen_drones
# (its networks were not kept: no better than the one it started from, docs/RESULTS.md)
# The generalist's task and pool; the exact camera, no GNSS error; three episodes in four with traffic, 2-8 other
# drones in each of those (sim.randomise), cars and people as the sensors run drew them; under the shield it flies
# with; best.pt chosen on validation worlds with six drones (missions/sensors/drones.yaml).
mission: missions/D1.yaml
init: models/generalist/last.pt
task: {state: jnn3d, actions: horizontal, frame_stack: 4, observe_setpoint: false, observe_bearing: true}
tasks: {worlds: procedural:0-999, distance_m: [20.0, 150.0], fence_margin_m: 5.0}
randomise: {stereo_share: 0.0, gnss_share: 0.0, traffic_share: 0.75, cars: [0, 12], people: [0, 20], drones: [2, 8]}
validation: {worlds: procedural:5000-5049, addresses_per_world: 2, seed: 0, every_steps: 10000,
             sensors: missions/sensors/drones.yaml}
collision_prevention: true
seed: 0
total_steps: 60000
learning_starts: 2000
epsilon_start: 0.2
epsilon_end: 0.05
epsilon_anneal_steps: 25000
learning_rate: 0.0001
num_envs: 8
n_step: 3
torch_threads: 1
checkpoint_every: 20000
