"""The PILCO double pendulum: the env against its definition and MuJoCo, the task's batched
reward against the env's, success and the safe variant's angle limit."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import torch

from pets.envs.double_pendulum import double_pendulum_tip, tip_distance
from pets.tasks import DOUBLE_PENDULUM_ANGLE_LIMIT, double_pendulum_preprocess, double_pendulum_reward, get_task


def test_env_matches_the_task_definition():
    env = gym.make("pets/DoublePendulum-v0")
    base = env.unwrapped
    assert base.dt == 0.1 and base.frame_skip == 10 and env.spec.max_episode_steps == 30
    np.testing.assert_array_equal(env.action_space.low, [-2.0, -2.0])
    np.testing.assert_array_equal(env.action_space.high, [2.0, 2.0])
    np.testing.assert_allclose(base.model.body_mass[1:], [0.5, 0.5])
    np.testing.assert_allclose(base.model.dof_damping, 0.0)
    # A thin uniform rod of 0.5 kg and 0.5 m: m l^2 / 12 about its centre (the capsule's caps add ~5%).
    np.testing.assert_allclose(base.model.body_inertia[1:, 0], 0.5 * 0.5**2 / 12, rtol=0.08)
    starts = np.array([env.reset(seed=s)[0] for s in range(400)])
    np.testing.assert_allclose(starts.mean(0), 0.0, atol=0.02)
    np.testing.assert_allclose(starts.std(0), 0.1, atol=0.01)


def test_tip_formula_matches_mujoco():
    env = gym.make("pets/DoublePendulum-v0").unwrapped
    rng = np.random.default_rng(1)
    for _ in range(10):
        theta = rng.uniform(-np.pi, np.pi, size=2)
        env.set_state(theta, np.zeros(2))
        mujoco.mj_forward(env.model, env.data)
        site = env.data.site("tip").xpos
        np.testing.assert_allclose(double_pendulum_tip(*theta), [site[0], site[2]], atol=1e-9)
    assert tip_distance(np.array([np.pi, 0.0, 0, 0])) < 1e-12  # upright: the tip 1 m up
    assert math.isclose(tip_distance(np.zeros(4)), 2.0)  # hanging: 2 m below the top


def test_reward_equals_the_envs():
    env = gym.make("pets/DoublePendulum-v0")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(120):  # random torques, 4 trials
        action = rng.uniform(-2, 2, size=2)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows.append((obs, action, next_obs, reward))
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    obs, action, next_obs, reward = (torch.as_tensor(np.array(c), dtype=torch.float64) for c in zip(*rows))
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
