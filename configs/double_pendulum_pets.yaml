# PETS on the PILCO reference double pendulum (pets/envs/double_pendulum.py: two 0.5 m, 0.5 kg
# links, +-2 Nm on each joint, 0.1 s control period, 30-step trials of 3 s): a random first
# trial, then probabilistic-ensemble MPC planned by iCEM over 1.5 s (15 steps). Planner sizes
# as configs/cartpole_pilco_pets.yaml (small enough for a CPU).
task: double_pendulum
seed: 0
trials: 15
random_trials: 1
video_every: 0
model:
  type: PE
  ensemble_size: 5
  hidden_size: 200
  num_layers: 3
  lr: 0.001
  weight_decay: 0.00005
  batch_size: 32
  max_epochs: 50
  patience: 5
planner:
  optimizer: icem
  icem:
    noise_beta: 2.0
    population_decay: 1.25
    keep_elites: 0.3
    execute_best: true
  horizon: 15
  population: 60
  elites: 6
  iterations: 4
  momentum: 0.1
  propagation: ts_inf
  particles: 5
