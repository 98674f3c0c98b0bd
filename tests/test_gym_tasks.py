"""Every built-in task's batched reward and termination functions equal its env's."""

import numpy as np
import pytest
import torch

from pets.tasks import TASKS, get_task

GYM_TASKS = [name for name in TASKS if name != "cartpole_swingup"]


def random_transitions(name: str, steps: int = 150, seed: int = 0):
    task = get_task(name)
    # The PILCO cart-pole observes with sensor noise and scores the true state; the batched
    # reward can only equal the env's on noise-free observations (the noise has its own test).
    env = task.make_env(noise_free=True)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(steps):
        action = rng.uniform(env.action_space.low, env.action_space.high)
        next_obs, reward, terminated, truncated, info = env.step(action)
        rows.append((obs, action, next_obs, reward, terminated))
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    return task, [torch.as_tensor(np.array(column), dtype=torch.float64) for column in zip(*rows)]


@pytest.mark.parametrize("name", GYM_TASKS)
def test_reward_and_termination_match_the_env(name):
    task, (obs, action, next_obs, reward, terminated) = random_transitions(name)
    assert obs.shape[-1] == task.make_env().observation_space.shape[0]
    torch.testing.assert_close(task.reward_fn(obs, action, next_obs), reward, atol=1e-5, rtol=1e-5)
    if task.termination_fn is None:
        assert not terminated.any()
    else:
        assert torch.equal(task.termination_fn(obs, action, next_obs), terminated.bool())


def test_terminating_tasks_do_terminate_under_random_actions():
    for name in ("hopper", "inverted_pendulum"):
        _, (*_, terminated) = random_transitions(name, steps=300)
        assert terminated.any(), name


@pytest.mark.parametrize("name", GYM_TASKS)
def test_preprocess_keeps_the_batch_shape(name):
    task, (obs, *_) = random_transitions(name, steps=5)
    features = task.obs_preprocess(obs.float().view(1, 5, -1))
    assert features.shape[:2] == (1, 5) and torch.isfinite(features).all()


def test_halfcheetah_observation_keeps_the_root_x():
    task = get_task("halfcheetah")
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    assert obs.shape == (18,)
    obs, *_ , info = env.step(np.zeros(6))
    assert obs[0] == pytest.approx(info["x_position"])
