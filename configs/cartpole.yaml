# Cart-pole swing-up, sized for a 2-core laptop CPU: the default of `python train.py`.
# A full run (1 random + 15 MPC trials of 200 steps) takes about 3 minutes on 2 cores;
# planning is iCEM at about 33 ms per 40 ms control step (see docs/results.md).
task: cartpole_swingup
seed: 0
trials: 15
random_trials: 1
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
