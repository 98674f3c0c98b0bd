# PETS on the cart-pole swing-up with an ensemble of variational integrator networks whose mass
# is learned as a function of the configuration, M(q) (model.vin_mass=configuration): the
# cart-pole's true mass matrix couples cart and pole through cos(theta), and its step carries
# the centrifugal force that a constant mass cannot express (pets/models/vin.py,
# configuration_mass_step). Otherwise configs/cartpole_vin.yaml, with longer fits (200 epochs,
# patience 20): on the same 400 transitions this model's 20-step error was 12.2% against 12.9%
# for the MLP ensemble and 17.8% for the constant-mass VIN fitted the same way, and 32.9% with
# the 50-epoch fit (docs/results.md). A step costs about 2.4x the constant-mass VIN's.
# PETS with it, 3 seeds: the issue-2 bar (150) first reached at trials 3, 2, 2 against 3, 4, 3
# for configs/cartpole.yaml, 183.7 over trials 11-15 against 181.4, 20-step open-loop error 0.2%
# against 1.8%; planning about 10x the MLP's time per step (docs/results.md).
task: cartpole_swingup
seed: 0
trials: 15
random_trials: 1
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
  horizon: 20
  population: 60
  elites: 6
  iterations: 4
  momentum: 0.1
  propagation: ts_inf
  particles: 5
