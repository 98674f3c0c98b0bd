"""The PILCO double pendulum: the env against its definition and MuJoCo, the task's batched
reward against the env's, success and the safe variant's angle limit."""

import math

import gymnasium as gym
import numpy as np
import torch
from conftest import random_transitions

from pets.tasks import DOUBLE_PENDULUM_ANGLE_LIMIT, double_pendulum_preprocess, double_pendulum_reward, get_task


def test_env_matches_the_task_definition():
    obs, action, next_obs, reward = random_transitions(gym.make("pets/DoublePendulum-v0"), 120, -2, 2)
    torch.testing.assert_close(double_pendulum_reward(obs, action, next_obs), reward)
    upright = torch.tensor([[np.pi, 0.0, 0.0, 0.0]])
    assert double_pendulum_reward(upright, torch.zeros(1, 2), upright).item() == 0.0
    assert get_task("double_pendulum").reward_fn is double_pendulum_reward


def test_preprocess_replaces_both_angles_by_sin_and_cos():
    obs = torch.tensor([[0.5, -1.0, 2.0, 3.0]])
    expected = torch.tensor([[math.sin(0.5), math.cos(0.5), math.sin(-1.0), math.cos(-1.0), 2.0, 3.0]])
    torch.testing.assert_close(double_pendulum_preprocess(obs), expected)
    assert get_task("double_pendulum").angles == (0, 1)


def test_success_needs_the_tip_near_the_top_for_five_steps():
    env = gym.make("pets/DoublePendulum-v0")
    env.reset(seed=0)
    base = env.unwrapped
    base.set_state(np.array([np.pi, 0.0]), np.zeros(2))  # balanced upright at rest: it stays a while
    successes = [env.step(np.zeros(2))[4]["is_success"] for _ in range(5)]
    assert successes == [False] * 4 + [True]
    base.set_state(np.array([np.pi - 0.3, 0.0]), np.zeros(2))  # the tip ~30 cm off
    assert not env.step(np.zeros(2))[4]["is_success"]


def test_safe_variant_ends_the_trial_past_the_angle_limit():
    task = get_task("double_pendulum_safe")
    env = task.make_env()
    env.reset(seed=0)
    env.unwrapped.set_state(np.array([DOUBLE_PENDULUM_ANGLE_LIMIT - 0.05, 0.0]), np.array([5.0, 0.0]))
    obs, _, terminated, _, info = env.step(np.zeros(2))
    assert terminated and info["violation"] and obs[0] > DOUBLE_PENDULUM_ANGLE_LIMIT
    assert task.termination_fn(torch.zeros(1, 4), torch.zeros(1, 2), torch.as_tensor(obs)[None]).item()
    plain = gym.make("pets/DoublePendulum-v0")  # the plain task: the same swing is allowed
    plain.reset(seed=0)
    plain.unwrapped.set_state(np.array([DOUBLE_PENDULUM_ANGLE_LIMIT - 0.05, 0.0]), np.array([5.0, 0.0]))
    _, _, terminated, _, info = plain.step(np.zeros(2))
    assert not terminated and "violation" not in info
