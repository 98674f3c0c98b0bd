"""The PILCO reference cart-pole (Deisenroth & Rasmussen, 2011) as a MuJoCo gymnasium env.

Observation ``[x, theta, x_dot, theta_dot]`` (m, rad, m/s, rad/s); theta = 0 hangs down,
theta = pi is upright. One action, the force on the cart in [-10, 10] N, held for the control
period of 0.1 s (10 physics steps of 0.01 s). Trials last 40 steps (4 s). The start hangs down
with N(0, 0.1^2) noise on every state entry. The reward is minus PILCO's saturating cost,
``-(1 - exp(-d^2 / (2 * 0.25^2)))`` with ``d`` the distance of the pole tip from its upright
position (0, 0.5); ``info["tip_distance"]`` gives ``d``; ``info["is_success"]`` applies Kamthe & Deisenroth's
success rule: the tip within 8 cm of upright for the last 10 steps (so far).

The observations carry the reference's sensor noise, ``N(0, 0.01^2)`` on every entry
(``plant.noise`` in its settings_cp.m; ``observation_noise`` sets it, 0 turns it off); the
reward, the success and the wall are judged on the true state (``SaturatingTipEnv``).

``wall`` (m, default None: no wall) puts Kamthe & Deisenroth's wall on the rail: the cart must
stay at ``x >= wall``. Crossing it ends the trial (``terminated``) and every step's info then
carries ``info["violation"]`` (True on the step that crossed); without a wall the key is absent.
Note that a trial ended early collects fewer (negative) rewards: judge safe runs by the
violation, not by the return alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pets.envs.cartpole_swingup import SaturatingTipEnv

POLE_LENGTH = 0.5  # m
COST_WIDTH = 0.25  # m
SUCCESS_DISTANCE, SUCCESS_STEPS = 0.08, 10  # m, steps
OBSERVATION_NOISE = 0.01  # std of the sensor noise on every observed entry (the reference's plant.noise)
MODEL_PATH = Path(__file__).with_name("cartpole_pilco.xml")


def tip_distance(obs: np.ndarray) -> np.ndarray:
    """Distance ``[...]`` of the pole tip from the upright tip position, in metres."""
    x, theta = obs[..., 0], obs[..., 1]
    dx, dz = x - POLE_LENGTH * np.sin(theta), -POLE_LENGTH * np.cos(theta) - POLE_LENGTH
    return np.sqrt(dx**2 + dz**2)


class CartpolePilcoEnv(SaturatingTipEnv):
    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 10}
    model_path, frame_skip_steps = MODEL_PATH, 10
    cost_width, success_distance, success_steps = COST_WIDTH, SUCCESS_DISTANCE, SUCCESS_STEPS

    def __init__(self, wall: float | None = None, observation_noise: float = OBSERVATION_NOISE, **kwargs):
        self.constraints = () if wall is None else ((0, float(wall), None),)
        self.observation_noise = float(observation_noise)
        super().__init__(**kwargs)

    def tip_distance(self, obs: np.ndarray) -> float:
        return float(tip_distance(obs))
