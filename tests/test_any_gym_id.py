"""Any gymnasium id runs: the model then learns the reward; bad ids and spaces fail clearly."""

import numpy as np
import pytest
import torch

import train
from pets.buffer import ReplayBuffer
from pets.config import ModelConfig
from pets.control.random import RandomAgent
from pets.models.ensemble import EnsembleModel
from pets.rollout import run_episode
from pets.tasks import get_task


def test_unknown_id_is_one_clear_error(tmp_path, capsys):
    assert train.main(["task=NoSuchEnv-v9", f"run_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert "NoSuchEnv-v9" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_discrete_actions_are_one_clear_error(tmp_path, capsys):
    with pytest.warns(UserWarning, match="learns the reward"):
        assert train.main(["task=CartPole-v1", f"run_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert "continuous actions" in err and "Discrete" in err
    assert not list(tmp_path.iterdir())


def test_generic_id_learns_the_reward(tmp_path):
    with pytest.warns(UserWarning, match="learns the reward"):
        task = get_task("Pendulum-v1")
    assert task.reward_fn is None
    env = task.make_env()
    buffer = ReplayBuffer(3, 1)
    agent = RandomAgent(env.action_space.low, env.action_space.high, np.random.default_rng(0))
    for episode in range(6):
        run_episode(env, agent, buffer, 200, seed=episode)
    model = EnsembleModel(3, 1, ModelConfig(hidden_size=128, num_layers=3, max_epochs=60, patience=10, batch_size=64),
                          learn_reward=True)
    data = buffer.transitions()
    train_rows, test_rows = slice(0, 1000), slice(1000, 1200)
    model.fit(type(data)(*(column[train_rows] for column in data)), np.random.default_rng(0))
    obs = torch.as_tensor(data.obs[test_rows]).expand(5, -1, -1)
    action = torch.as_tensor(data.action[test_rows]).expand(5, -1, -1)
    mean, _ = model.predict_delta(obs, action)
    predicted_reward = mean[..., -1].mean(0).detach().numpy()
    true_reward = data.reward[test_rows]
    r2 = 1 - np.mean((predicted_reward - true_reward) ** 2) / np.var(true_reward)
    assert mean.shape[-1] == 4  # 3 state deltas + the reward
    assert r2 > 0.9, r2


def test_generic_id_runs_the_loop(tmp_path):
    with pytest.warns(UserWarning, match="learns the reward"):
        assert train.main(["--config", "configs/debug.yaml", "task=Pendulum-v1", "trials=1",
                           f"run_dir={tmp_path}"]) == 0
    (run_dir,) = tmp_path.iterdir()
    assert run_dir.name.startswith("Pendulum-v1__debug__seed0__")
