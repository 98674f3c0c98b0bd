# PETS with an ensemble of variational integrator networks on the PILCO reference double
# pendulum (pets/envs/double_pendulum.py: two 0.5 m, 0.5 kg links, +-2 Nm on each joint, 0.1 s
# control period, 30-step trials of 3 s). Everything but the model is
# configs/double_pendulum_pets.yaml's; the VIN networks are 2 x 64 as in configs/cartpole_vin.yaml.
task: double_pendulum
seed: 0
trials: 15
random_trials: 1
video_every: 0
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
  horizon: 15
  population: 60
  elites: 6
  iterations: 4
  momentum: 0.1
  propagation: ts_inf
  particles: 5
