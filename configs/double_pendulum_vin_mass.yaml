# PETS on the PILCO reference double pendulum with an ensemble of variational integrator
# networks whose mass is learned as a function of the configuration, M(q)
# (model.vin_mass=configuration): the double pendulum's true mass matrix couples the links through
# cos(theta2). Otherwise configs/double_pendulum_vin.yaml, with the longer fits of
# configs/cartpole_vin_mass.yaml (200 epochs, patience 20).
# The steps are adaptive (model.vin_max_step): the outer link whips past 40 rad/s, and one
# implicit step of the 0.1 s control period (or four fixed ones) at such speeds stops
# contracting, so open-loop rollouts ran away to infinity and one seed's fit ended in NaN
# (docs/results.md). Here each period takes at least 4 steps, and a fast state as many more as
# keep every angle's change per step within 0.5 rad at the step's starting velocity, at most 16
# (so above 80 rad/s a step moves more). Planning costs ~90x the MLP's (docs/results.md).
task: double_pendulum
seed: 0
trials: 15
random_trials: 1
video_every: 0
model:
  type: VIN_PE
  vin_mass: configuration
  vin_substeps: 4
  vin_max_step: 0.5
  vin_max_substeps: 16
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
