# PILCO on the package's cart-pole swing-up (pole 0.6 m, force within +-30 N), at PILCO's
# control period of 0.1 s (task cartpole_swingup_10hz: 5 physics steps of 0.02 s per action,
# not 2) and 4 s trials, so that policy search has the 40-step horizon of the reference. The
# return is the swing-up's own reward summed over the 40 steps; the policy minimises PILCO's
# saturating cost on the tip (width 0.6 m).
task: cartpole_swingup_10hz
controller: pilco
trials: 10
random_trials: 1
trial_length: 40
video_every: 0
model:
  type: GP
  gp_max_points: 300
  gp_iterations: 100
pilco:
  policy: rbf
  centres: 10
  iterations: 150
