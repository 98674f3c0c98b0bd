# Cart-pole swing-up with MPPI (Williams et al., 2017) instead of iCEM: the default config's
# model and propagation, MPPI's update and Savitzky-Golay smoothing of the nominal sequence.
# Population and iterations match the number of candidates iCEM scores per step in
# configs/cartpole.yaml (60 + 48 + 38 + 30 = 176 there; 44 x 4 = 176 here).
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
  optimizer: mppi
  horizon: 20
  population: 44
  elites: 6  # not used by MPPI
  iterations: 4
  propagation: ts_inf
  particles: 5
  mppi:
    temperature: 1.0
    noise_std: 0.5
    smoothing_window: 5
    smoothing_order: 2
