# PILCO on gymnasium's Pendulum-v1 (max torque 2 N m, 0.05 s control period), as the state
# [theta, theta_dot] (task `pendulum`). Pendulum-v1 starts anywhere (theta ~ U(-pi, pi)), so
# policy search starts from that spread; the cost is PILCO's saturating cost on the tip
# (width 0.5 m), the reported return Pendulum-v1's own. Trials of 100 steps (5 s, half the
# env's episode) keep policy search affordable on a laptop CPU.
task: pendulum
controller: pilco
trials: 10
random_trials: 1
trial_length: 100
video_every: 0
model:
  type: GP
  gp_max_points: 300
  gp_iterations: 100
pilco:
  policy: rbf
  centres: 20
  iterations: 75
