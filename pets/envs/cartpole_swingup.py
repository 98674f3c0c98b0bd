"""MuJoCo cart-pole swing-up, the task of Chua et al. (2018), as a gymnasium env.

Observation ``[x, theta, x_dot, theta_dot]`` (m, rad, m/s, rad/s); theta = 0 hangs down,
theta = pi is upright. One action in [-3, 3] drives the cart. The physics step is 0.02 s
and each env step repeats the action for 2 of them (dt = 0.04 s); episodes last 200 steps
(truncation, never termination).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from pets.constraints import box_violated

POLE_LENGTH = 0.6  # m
ACTION_COST = 0.01
MODEL_PATH = Path(__file__).with_name("cartpole_swingup.xml")


def pole_tip(x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Pole tip position ``[..., 2]`` (horizontal, vertical) in metres."""
    return np.stack([x - POLE_LENGTH * np.sin(theta), -POLE_LENGTH * np.cos(theta)], axis=-1)


def swingup_reward_np(next_obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Reward of reaching ``next_obs [..., 4]`` with ``action [..., 1]``: tip near upright."""
    tip = pole_tip(next_obs[..., 0], next_obs[..., 1])
    target = np.array([0.0, POLE_LENGTH])
    distance_sq = np.sum((tip - target) ** 2, axis=-1)
    return np.exp(-distance_sq / POLE_LENGTH**2) - ACTION_COST * np.sum(action**2, axis=-1)


class MujocoCartpoleEnv(MujocoEnv):
    """What the cart-pole envs share (and the double pendulum, whose two joints give the same
    layout): observation ``[x, theta, x_dot, theta_dot]`` from qpos ++ qvel, the start hanging
    down with N(0, init_noise^2) noise on every entry. Subclasses set
    ``model_path`` and ``frame_skip_steps`` and write ``step``."""

    model_path: Path
    frame_skip_steps: int

    def __init__(self, render_mode: str | None = None, width: int = 160, height: int = 120,
                 init_noise: float = 0.1, frame_skip: int | None = None):
        """``frame_skip``: physics steps per control step (the class's own by default)."""
        self.init_noise = init_noise
        if frame_skip is not None:  # the frame rate follows the control period
            fps = type(self).metadata["render_fps"] * self.frame_skip_steps / frame_skip
            self.metadata = type(self).metadata | {"render_fps": round(fps)}
        observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)
        super().__init__(str(self.model_path), frame_skip=frame_skip or self.frame_skip_steps,
                         observation_space=observation_space, render_mode=render_mode, width=width, height=height,
                         camera_name="side")

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float64)

    def reset_model(self) -> np.ndarray:
        qpos = self.init_qpos + self.np_random.normal(0.0, self.init_noise, size=self.model.nq)
        qvel = self.init_qvel + self.np_random.normal(0.0, self.init_noise, size=self.model.nv)
        self.set_state(qpos, qvel)
        return self._get_obs()


class CartpoleSwingupEnv(MujocoCartpoleEnv):
    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 25}
    model_path, frame_skip_steps = MODEL_PATH, 2

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low,
                         self.action_space.high)
        self.do_simulation(action, self.frame_skip)
        obs = self._get_obs()
        reward = float(swingup_reward_np(obs, action))
        if self.render_mode == "human":
            self.render()
        tip = pole_tip(obs[0], obs[1])
        return obs, reward, False, False, {"tip_x": tip[0], "tip_z": tip[1]}


class SaturatingTipEnv(MujocoCartpoleEnv):
    """What the PILCO reference tasks share (cart-pole, double pendulum): reward minus PILCO's
    saturating cost ``1 - exp(-d^2 / (2 cost_width^2))`` of the tip's distance ``d`` from upright
    (``tip_distance``, in ``info["tip_distance"]``); ``info["is_success"]`` once the tip has been
    within ``success_distance`` for the last ``success_steps`` steps; and optional box
    constraints on the state (``self.constraints``, ``pets.constraints``): crossing one ends the
    trial, and every step's info then carries ``info["violation"]``.

    ``observation_noise`` (std, in the observation's units; 0 by default) is sensor noise: each
    observation is the true state plus ``N(0, std^2)`` on every entry, drawn from the env's
    generator. Reward, success and constraints are judged on the true state, as the MATLAB
    reference's rollouts score the true state while the learner sees the noisy one."""

    cost_width: float
    success_distance: float
    success_steps: int
    constraints: tuple = ()
    observation_noise: float = 0.0

    def tip_distance(self, obs: np.ndarray) -> float:
        raise NotImplementedError

    def _observe(self, state: np.ndarray) -> np.ndarray:
        if not self.observation_noise:
            return state
        return state + self.np_random.normal(0.0, self.observation_noise, size=state.shape)

    def reset_model(self) -> np.ndarray:
        self.recent_distances: list[float] = []
        return self._observe(super().reset_model())

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        self.do_simulation(action, self.frame_skip)
        obs = self._get_obs()
        distance = float(self.tip_distance(obs))
        reward = -(1.0 - np.exp(-(distance**2) / (2 * self.cost_width**2)))
        if self.render_mode == "human":
            self.render()
        self.recent_distances = (self.recent_distances + [distance])[-self.success_steps:]
        window = self.recent_distances
        success = len(window) == self.success_steps and max(window) < self.success_distance
        info = {"tip_distance": distance, "is_success": success}
        terminated = False
        if self.constraints:  # the same rule as the task's, on this one state
            terminated = info["violation"] = bool(box_violated(torch.from_numpy(obs), self.constraints))
        return self._observe(obs), reward, terminated, False, info
