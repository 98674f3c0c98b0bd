# Half-cheetah (gymnasium HalfCheetah-v5, 1000-step trials), sized for a 2-core CPU:
# a smaller planner than Chua et al.'s (see halfcheetah_paper.yaml), iCEM, TS-inf.
task: halfcheetah
trials: 20
random_trials: 1
model:
  type: PE
  ensemble_size: 5
  hidden_size: 200
  num_layers: 4
  # Small batches matter: with batch 256 the first fits (4k transitions) saw ~250 gradient
  # steps and the model could not predict forward motion (docs/results.md).
  batch_size: 32
  max_epochs: 30
  patience: 5
  # Standardised deltas (velocities and angles differ by two orders of magnitude): 967 at
  # trials 19-20 against 905 with raw deltas (docs/results.md).
  normalize_targets: true
  # Every member trains on all the data, not on a bootstrap resample as in Chua et al.: with
  # 1k-20k transitions that fits better (holdout MSE 0.0124 vs 0.0143 on the same data) and,
  # with 10 particles, gave 1251 at trials 19-20 against 1113 (1 seed; docs/results.md).
  bootstrap: false
planner:
  optimizer: icem
  horizon: 10  # beats 20 and 30 with this model, at half the cost of 20 (docs/results.md)
  population: 150
  elites: 15
  iterations: 4
  momentum: 0.1
  propagation: ts_inf
  # 20 particles scored 13% more than 5 on the same model at 2.5x the planning time; 10 is
  # between (65 ms per step against 45 with 5).
  particles: 10
  # bf16 where the CPU multiplies it natively (79 ms per step against 103 in fp32 on an AMX
  # Xeon), fp32 where it would be emulated (an AVX2 EPYC: 6.3 s per step in bf16, 238 ms in fp32).
  precision: auto
