# PETS on the PILCO reference cart-pole (pets/envs/cartpole_pilco.py: 0.1 s control period,
# 40-step trials, +-10 N), for the side-by-side with PILCO (configs/cartpole_pilco.yaml): the
# same random first trial, then probabilistic-ensemble MPC planned by iCEM over 2 s (20 steps).
task: cartpole_pilco
seed: 0
trials: 10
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
  horizon: 20
  population: 60
  elites: 6
  iterations: 4
  momentum: 0.1
  propagation: ts_inf
  particles: 5
