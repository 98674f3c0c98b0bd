# PETS on the cart-pole swing-up with an ensemble of variational integrator networks as the
# model (pets/models/vin_model.py): each member a forced, damped velocity-Verlet integrator of
# a learned potential U(q), a constant mass, a learned input map B(q) and damping, stepped
# over the 0.05 s control period, with a Gaussian head. The planner is configs/cartpole.yaml's.
# The networks are 2 x 64 (the VIN paper's scale): a VIN's step runs the potential's MLP and
# its gradient twice and the input map twice, about 8x the MLP's cost at equal width, and
# at 3 x 200 it planned in about 500 ms per step on one core.
task: cartpole_swingup
seed: 0
trials: 15
random_trials: 1
model:
  type: VIN_PE
  ensemble_size: 5
  hidden_size: 64
  num_layers: 2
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
