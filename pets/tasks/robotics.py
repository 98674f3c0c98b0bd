"""gymnasium-robotics: FetchReach with its dict observation flattened, and the wrapper any
dict-observation env gets."""

from __future__ import annotations

import contextlib
import io

import gymnasium as gym
import numpy as np
import torch

from pets.tasks.base import Task, Tensor


class GoalObservation(gym.ObservationWrapper):
    """Flattens a goal-conditioned dict observation to ``[observation, desired_goal]``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        spaces = env.observation_space
        size = spaces["observation"].shape[0] + spaces["desired_goal"].shape[0]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float64)

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([observation["observation"], observation["desired_goal"]])


FETCH_REACH_THRESHOLD = 0.05  # m; gymnasium-robotics' distance_threshold


def fetch_reach_distance(obs: Tensor) -> Tensor:
    """Gripper (observation 0:3) to goal (the last 3 entries) in metres."""
    return torch.linalg.vector_norm(obs[..., :3] - obs[..., -3:], dim=-1)


FETCH_REACH_FEATURES = [0, 1, 2, 5, 6, 7, 10, 11, 12]


def fetch_reach_preprocess(obs: Tensor) -> Tensor:
    """Gripper position and velocity, and the goal. FetchReach blocks the gripper, so its finger
    state and velocity (observation 3-4 and 8-9) are constant: as inputs they would only amplify
    prediction noise (their spread in the data is ~1e-6)."""
    return obs[..., FETCH_REACH_FEATURES]


def fetch_reach_reward(obs: Tensor, action: Tensor, next_obs: Tensor) -> Tensor:
    """The dense variant of the env's reward: minus the gripper's distance to the goal."""
    return -fetch_reach_distance(next_obs)


def _register_robotics() -> None:
    # Its import prints a notice about the Adroit tasks' rewards to stderr; pets has no Adroit task.
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)


TASKS: dict[str, Task] = {
    "fetch_reach": Task(
        name="fetch_reach", env_id="FetchReach-v4", reward_fn=fetch_reach_reward,
        obs_preprocess=fetch_reach_preprocess, static_obs=(10, 11, 12),
        env_kwargs={"reward_type": "dense"}, wrappers=(GoalObservation,),
    ),
}


def flatten_dict_observation(env: gym.Env) -> gym.Env:
    """Goal dicts become ``[observation, desired_goal]``; other dicts are flattened; boxes stay."""
    space = env.observation_space
    if isinstance(space, gym.spaces.Dict):
        if {"observation", "desired_goal"} <= set(space.spaces):
            return GoalObservation(env)
        return gym.wrappers.FlattenObservation(env)
    return env
