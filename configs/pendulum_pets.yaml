# PETS on gymnasium's Pendulum-v1 as [theta, theta_dot] (task `pendulum`), trials of 100 steps
# like configs/pendulum_pilco.yaml, so the two compare.
task: pendulum
trials: 10
random_trials: 1
trial_length: 100
video_every: 0
model:
  type: PE
  ensemble_size: 5
  hidden_size: 200
  num_layers: 3
  max_epochs: 50
  patience: 5
planner:
  optimizer: icem
  horizon: 20
  population: 60
  elites: 6
  iterations: 4
  propagation: ts_inf
  particles: 5
