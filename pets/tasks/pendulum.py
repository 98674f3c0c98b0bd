"""Pendulums: gymnasium's Pendulum-v1 as a state with an angle, and the PILCO reference double
pendulum (with its angle limit for safe exploration)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch

from pets.constraints import BoxConstraint, violation_termination
from pets.envs import DOUBLE_PENDULUM_ID
from pets.tasks.base import Task, Tensor

# --- gymnasium's Pendulum-v1, as a state with an angle --------------------------------------
PENDULUM_LENGTH, PENDULUM_COST_WIDTH, PENDULUM_MAX_TORQUE = 1.0, 0.5, 2.0  # m, m, N m (Pendulum-v1's l, max_torque)


class PendulumAngleObservation(gym.ObservationWrapper):
    """Pendulum-v1's observation ``[cos, sin, theta_dot]`` -> ``[theta, theta_dot]`` with theta the
    env's own angle (0 upright), which it integrates without wrapping: a model of the state then
    sees no 2 pi jumps, and sin/cos of it are what the GP and the policy take."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(self.env.unwrapped.state, dtype=np.float64).copy()


def pendulum_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """Pendulum-v1's reward on ``obs [N, 2]`` (the state acted in) and the clipped torque:
    ``-(wrap(theta)^2 + 0.1 theta_dot^2 + 0.001 u^2)``."""
    theta, theta_dot = obs[..., 0], obs[..., 1]
    wrapped = torch.remainder(theta + torch.pi, 2 * torch.pi) - torch.pi
    torque = action[..., 0].clamp(-PENDULUM_MAX_TORQUE, PENDULUM_MAX_TORQUE)
    return -(wrapped**2 + 0.1 * theta_dot**2 + 0.001 * torque**2)


def _pendulum_tip_cost() -> tuple[Tensor, Tensor]:
    """(t, W) on ``z = [theta, theta_dot, sin theta, cos theta]``: the tip ``l (sin, cos)`` scored
    against the top ``(0, l)`` with width 0.5 m."""
    C = torch.zeros(2, 4, dtype=torch.float64)
    C[0, 2], C[1, 3] = PENDULUM_LENGTH, PENDULUM_LENGTH
    target = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    return target, C.T @ C / PENDULUM_COST_WIDTH**2


# --- the PILCO double pendulum -----------------------------------------------------------------
DOUBLE_PENDULUM_LINK, DOUBLE_PENDULUM_COST_WIDTH = 0.5, 0.5  # m; must match pets/envs/double_pendulum.*
DOUBLE_PENDULUM_ANGLE_LIMIT = 1.25 * math.pi
"""rad: the safe variant keeps the inner link within 225 degrees of hanging either way, so it
may reach upright (+-pi) from either side and overshoot it by 45 degrees, but never turn a
full revolution (on a real rig, the cable to the outer motor would wind up)."""
DOUBLE_PENDULUM_CONSTRAINTS: tuple[BoxConstraint, ...] = (
    (0, -DOUBLE_PENDULUM_ANGLE_LIMIT, DOUBLE_PENDULUM_ANGLE_LIMIT),)


def _tip_reward(theta1: Tensor, outer: Tensor) -> Tensor:
    """Minus PILCO's saturating cost of the tip's distance from upright (0, 1 m), from both
    links' own angles from hanging."""
    dx = -DOUBLE_PENDULUM_LINK * (torch.sin(theta1) + torch.sin(outer))
    dz = -DOUBLE_PENDULUM_LINK * (torch.cos(theta1) + torch.cos(outer)) - 2 * DOUBLE_PENDULUM_LINK
    return -(1 - torch.exp(-(dx**2 + dz**2) / (2 * DOUBLE_PENDULUM_COST_WIDTH**2)))


def double_pendulum_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """Minus PILCO's saturating cost of the tip's distance from upright (0, 1 m), on
    ``next_obs [N, 4] = [theta1, theta2 (relative), theta1_dot, theta2_dot]``."""
    return _tip_reward(next_obs[..., 0], next_obs[..., 0] + next_obs[..., 1])


class AbsoluteAngles(gym.ObservationWrapper):
    """The double pendulum's observation ``[theta1, theta2, theta1_dot, theta2_dot]`` (the outer
    link relative to the inner) -> ``[theta1, phi2, theta1_dot, phi2_dot]`` with ``phi2 = theta1 +
    theta2`` the outer link's own angle from hanging, as PILCO's double pendulum is written: the
    tip is then linear in the sines and cosines of the two angles, which PILCO's and GP-MPC's
    closed-form expected cost needs. ``theta1`` (and so the inner link's angle limit) is unchanged."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        theta1, theta2, omega1, omega2 = observation
        return np.array([theta1, theta1 + theta2, omega1, omega1 + omega2], dtype=np.float64)


def double_pendulum_absolute_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """``double_pendulum_reward`` on ``next_obs [N, 4] = [theta1, phi2, theta1_dot, phi2_dot]``
    (absolute angles, ``AbsoluteAngles``)."""
    return _tip_reward(next_obs[..., 0], next_obs[..., 1])


def _double_pendulum_tip_cost() -> tuple[Tensor, Tensor]:
    """(t, W) on ``z = [theta1, phi2, theta1_dot, phi2_dot, sin theta1, sin phi2, cos theta1,
    cos phi2]`` (absolute angles): the tip is ``C z`` with rows ``-l (sin theta1 + sin phi2)`` and
    ``-l (cos theta1 + cos phi2)``, and ``C t = (0, 2 l)`` (both links upright)."""
    C = torch.zeros(2, 8, dtype=torch.float64)
    C[0, 4], C[0, 5], C[1, 6], C[1, 7] = (-DOUBLE_PENDULUM_LINK,) * 4
    target = torch.tensor([torch.pi, torch.pi, 0.0, 0.0, 0.0, 0.0, -1.0, -1.0], dtype=torch.float64)
    return target, C.T @ C / DOUBLE_PENDULUM_COST_WIDTH**2


def double_pendulum_preprocess(obs: Tensor) -> Tensor:
    """[theta1, theta2, theta1_dot, theta2_dot] -> [sin, cos theta1, sin, cos theta2, theta1_dot, theta2_dot]."""
    angles = obs[..., :2]
    return torch.cat([torch.stack([torch.sin(angles), torch.cos(angles)], -1).flatten(-2), obs[..., 2:]], dim=-1)


TASKS: dict[str, Task] = {
    # Pendulum-v1 starts anywhere: theta ~ U(-pi, pi), theta_dot ~ U(-1, 1) (these are their stds).
    "pendulum": Task(
        name="pendulum",
        env_id="Pendulum-v1",
        reward_fn=pendulum_reward,
        obs_preprocess=lambda obs: torch.cat([torch.sin(obs[..., :1]), torch.cos(obs[..., :1]), obs[..., 1:]], -1),
        angles=(0,),
        positions=(0,),
        velocities=(1,),
        saturating_cost=_pendulum_tip_cost(),
        start_distribution=((0.0, 0.0), (float(np.pi / np.sqrt(3)), float(1 / np.sqrt(3)))),
        wrappers=(PendulumAngleObservation,),
    ),
    "double_pendulum": Task(
        name="double_pendulum", env_id=DOUBLE_PENDULUM_ID, reward_fn=double_pendulum_reward,
        obs_preprocess=double_pendulum_preprocess, angles=(0, 1), positions=(0, 1), velocities=(2, 3),
    ),
    # The safe-exploration double pendulum: the inner link's angle limited (crossing it ends the
    # trial), observed in absolute angles (AbsoluteAngles) so that PILCO and GP-MPC have their
    # closed-form cost. The start: the env's N(0, 0.1^2) per entry in its own (relative)
    # coordinates, so phi2 = theta1 + theta2 has variance 0.02 and covariance 0.01 with theta1
    # (and alike for the velocities).
    "double_pendulum_safe": Task(
        name="double_pendulum_safe", env_id=DOUBLE_PENDULUM_ID, reward_fn=double_pendulum_absolute_reward,
        termination_fn=violation_termination(DOUBLE_PENDULUM_CONSTRAINTS),
        obs_preprocess=double_pendulum_preprocess, angles=(0, 1), positions=(0, 1), velocities=(2, 3),
        env_kwargs={"angle_limit": DOUBLE_PENDULUM_ANGLE_LIMIT}, wrappers=(AbsoluteAngles,),
        saturating_cost=_double_pendulum_tip_cost(),
        start_distribution=((0.0,) * 4, (0.1, 0.1 * math.sqrt(2), 0.1, 0.1 * math.sqrt(2))),
        start_covariance=((0.01, 0.01, 0.0, 0.0), (0.01, 0.02, 0.0, 0.0), (0.0, 0.0, 0.01, 0.01),
                          (0.0, 0.0, 0.01, 0.02)),
        constraints=DOUBLE_PENDULUM_CONSTRAINTS, reward_after_termination=-1.0,
    ),
}
