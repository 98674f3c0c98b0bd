# PETS on the PILCO reference double pendulum with an ensemble of variational integrator
# networks whose mass is learned as a function of the configuration, M(q)
# (model.vin_mass=configuration): the double pendulum's true mass matrix couples the links through
# cos(theta2). Otherwise configs/double_pendulum_vin.yaml, with the longer fits of
# configs/cartpole_vin_mass.yaml (200 epochs, patience 20).
# A known limit: at this task's 0.1 s control period and its speeds (up to ~70 rad/s) the
# step's implicit equation stops contracting, and open-loop rollouts of 5-20 steps diverge for
# some members (docs/results.md); the planner scores those candidates -inf. With
# model.vin_substeps=4 it swung the pendulum up on seeds 0 and 1 (first success at trials 13 and
# 11, the only model here that did) and seed 2's fit stopped with a NaN loss: not yet the default.
task: double_pendulum
seed: 0
trials: 15
random_trials: 1
video_every: 0
model:
  type: VIN_PE
  vin_mass: configuration
  ensemble_size: 5
  hidden_size: 64
  num_layers: 2
  lr: 0.001
  weight_decay: 0.00005
  batch_size: 32
  max_epochs: 200
  patience: 20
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
