"""The PILCO double pendulum: the env against its definition and MuJoCo, the task's batched
reward against the env's, success and the safe variant's angle limit."""

import math

import gymnasium as gym
import numpy as np
import torch
from conftest import random_transitions

from pets.models.moments import expected_saturating_cost, trig_augment, trig_points
from pets.tasks import (
    DOUBLE_PENDULUM_ANGLE_LIMIT,
    double_pendulum_absolute_reward,
    double_pendulum_preprocess,
    double_pendulum_reward,
    get_task,
)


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


def test_safe_variant_observes_absolute_angles_and_its_reward_matches_the_env():
    task = get_task("double_pendulum_safe")
    env = task.make_env()
    obs, _ = env.reset(seed=3)
    qpos, qvel = env.unwrapped.data.qpos, env.unwrapped.data.qvel
    np.testing.assert_allclose(obs, [qpos[0], qpos[0] + qpos[1], qvel[0], qvel[0] + qvel[1]])
    obs, action, next_obs, reward = random_transitions(task.make_env(), 150, -2, 2)
    assert task.reward_fn is double_pendulum_absolute_reward
    torch.testing.assert_close(task.reward_fn(obs, action, next_obs), reward)
    # The same transitions in the plain task's relative angles give the same reward.
    relative = torch.stack([next_obs[:, 0], next_obs[:, 1] - next_obs[:, 0], next_obs[:, 2],
                            next_obs[:, 3] - next_obs[:, 2]], 1)
    torch.testing.assert_close(double_pendulum_reward(obs, action, relative), reward)


def test_safe_variant_saturating_cost_is_minus_the_reward_and_its_expectation_matches_monte_carlo():
    task = get_task("double_pendulum_safe")
    target, weight = task.saturating_cost
    g = torch.Generator().manual_seed(0)
    states = torch.randn(64, 4, generator=g, dtype=torch.float64) * torch.tensor([2.0, 2.0, 3.0, 3.0],
                                                                                  dtype=torch.float64)
    zero = torch.zeros(8, 8, dtype=torch.float64)
    costs = torch.stack([expected_saturating_cost(z, zero, target, weight) for z in trig_points(states, (0, 1))])
    reward = task.reward_fn(states, torch.zeros(64, 2), states)
    torch.testing.assert_close(costs, -reward)
    # Near the top under a Gaussian state: PILCO scores the moment-matched Gaussian of the
    # augmented state z (sin/cos of a Gaussian are not Gaussian); the closed form against samples
    # of that Gaussian, the cost computed on them entry by entry.
    mean = torch.tensor([2.8, 3.3, 0.5, -0.4], dtype=torch.float64)
    root = 0.3 * torch.randn(4, 4, generator=g, dtype=torch.float64)
    cov = root @ root.T + 0.01 * torch.eye(4, dtype=torch.float64)
    z = trig_augment(mean, cov, [0, 1])
    values, vectors = torch.linalg.eigh(z.cov)
    white = torch.randn(200_000, 8, generator=g, dtype=torch.float64)
    samples = z.mean + (white * values.clamp_min(0).sqrt()) @ vectors.T
    link = 0.5
    dx = -link * (samples[:, 4] + samples[:, 5])
    dz = -link * (samples[:, 6] + samples[:, 7]) - 2 * link
    monte_carlo = (1 - torch.exp(-(dx**2 + dz**2) / (2 * 0.5**2))).mean()
    closed = expected_saturating_cost(z.mean, z.cov, target, weight)
    assert abs(float(closed - monte_carlo)) < 3e-3, (float(closed), float(monte_carlo))


def test_safe_variant_start_distribution_matches_the_env_resets():
    task = get_task("double_pendulum_safe")
    env = task.make_env()
    starts = np.array([env.reset(seed=seed)[0] for seed in range(2000)])
    mean, std = (np.array(v) for v in task.start_distribution)
    np.testing.assert_allclose(starts.mean(0), mean, atol=0.015)
    np.testing.assert_allclose(starts.std(0), std, rtol=0.06)
    covariance = np.array(task.start_covariance)
    np.testing.assert_allclose(np.diag(covariance), std**2)
    np.testing.assert_allclose(np.cov(starts.T), covariance, atol=0.0015)  # the correlations too
