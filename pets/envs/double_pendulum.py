"""The PILCO reference double pendulum (Deisenroth et al., 2015) as a MuJoCo gymnasium env.

Two uniform links of 0.5 m and 0.5 kg each (the tip reaches 1 m above the pivot), a motor on
each joint with torque in [-2, 2] Nm, held for the control period of 0.1 s (10 physics steps
of 0.01 s). Observation ``[theta1, theta2, theta1_dot, theta2_dot]`` (rad, rad/s): theta1 the
inner link's angle from hanging down, theta2 the outer link's angle relative to the inner
one; upright is theta1 = pi, theta2 = 0. Trials last 30 steps (3 s, as the reference). The
start hangs down with N(0, 0.1^2) noise on every state entry. The reward is minus PILCO's
saturating cost ``-(1 - exp(-d^2 / (2 * 0.5^2)))``, ``d`` the tip's distance from its upright
position (0, 1); ``info["tip_distance"]`` gives ``d``. ``info["is_success"]``: the tip within
22 cm of upright for the last 5 steps (0.5 s) so far, so at the trial's end it judges the
trial's last half second.

``angle_limit`` (rad, default None: free) constrains the inner link to
``|theta1| <= angle_limit``; crossing it ends the trial and every step's info then carries
``info["violation"]`` (as the cart-pole's wall, ``pets/envs/cartpole_pilco.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pets.envs.cartpole_swingup import SaturatingTipEnv

LINK_LENGTH = 0.5  # m, each link
COST_WIDTH = 0.5  # m
SUCCESS_DISTANCE, SUCCESS_STEPS = 0.22, 5  # m, steps
MODEL_PATH = Path(__file__).with_name("double_pendulum.xml")


def double_pendulum_tip(theta1: np.ndarray, theta2: np.ndarray) -> np.ndarray:
    """Tip position ``[..., 2]`` (horizontal, vertical) in metres, the pivot at the origin."""
    outer = theta1 + theta2
    return np.stack([-LINK_LENGTH * (np.sin(theta1) + np.sin(outer)),
                     -LINK_LENGTH * (np.cos(theta1) + np.cos(outer))], axis=-1)


def tip_distance(obs: np.ndarray) -> np.ndarray:
    """Distance ``[...]`` of the tip from the upright tip position (0, 2 l), in metres."""
    tip = double_pendulum_tip(obs[..., 0], obs[..., 1])
    return np.hypot(tip[..., 0], tip[..., 1] - 2 * LINK_LENGTH)


class DoublePendulumEnv(SaturatingTipEnv):
    """Shares the cart-pole envs' layout (observation qpos ++ qvel, noisy hanging start)."""

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 10}
    model_path, frame_skip_steps = MODEL_PATH, 10
    cost_width, success_distance, success_steps = COST_WIDTH, SUCCESS_DISTANCE, SUCCESS_STEPS

    def __init__(self, angle_limit: float | None = None, **kwargs):
        self.constraints = () if angle_limit is None else ((0, -float(angle_limit), float(angle_limit)),)
        super().__init__(**kwargs)

    def tip_distance(self, obs: np.ndarray) -> float:
        return float(tip_distance(obs))
