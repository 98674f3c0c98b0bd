"""bfloat16 planning must choose nearly the same actions as float32 planning."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

from pets.buffer import ReplayBuffer
from pets.config import ModelConfig, PlannerConfig
from pets.control.mpc import MPCAgent
from pets.control.random import RandomAgent
from pets.models.ensemble import EnsembleModel
from pets.planning.propagation import rollout_returns
from pets.rollout import run_episode
from pets.tasks import get_task


@pytest.fixture(scope="module")
def fitted():
    torch.manual_seed(0)
    task = get_task("cartpole_swingup")
    env = gym.make(task.env_id)
    buffer = ReplayBuffer(4, 1)
    agent = RandomAgent(env.action_space.low, env.action_space.high, np.random.default_rng(0))
    for episode in range(3):
        run_episode(env, agent, buffer, 200, seed=episode)
    model = EnsembleModel(4, 1, ModelConfig(hidden_size=64, num_layers=3, max_epochs=20), task.obs_preprocess)
    model.fit(buffer.transitions(), np.random.default_rng(0))
    return task, model, buffer.transitions()


def test_bf16_network_predicts_what_fp32_does(fitted):
    task, model, data = fitted
    obs = torch.as_tensor(data.obs[:500]).expand(5, -1, -1)
    action = torch.as_tensor(data.action[:500]).expand(5, -1, -1)
    x = torch.cat([task.obs_preprocess(obs), action], dim=-1)
    mean32, logvar32 = model.planning_network(torch.float32)(x)
    mean16, logvar16 = model.planning_network(torch.bfloat16)(x)
    scale = mean32.abs().mean()
    assert (mean16 - mean32).abs().mean() < 0.02 * scale
    assert (logvar16 - logvar32).abs().mean() < 0.05


@pytest.mark.filterwarnings("ignore:planner.precision=bfloat16")  # bf16 on purpose, native or not
@pytest.mark.parametrize("optimizer", ["cem", "icem"])
def test_bf16_planning_chooses_nearly_the_same_action(fitted, optimizer):
    """Same model, state and noise draws; only the matmul precision differs. The first
    actions must nearly agree, and the bf16 plan must be about as good under the fp32 model.
    (The start state, hanging still, is left out: there pushing left and right are equally
    good, and either precision may pick either.)"""
    task, model, data = fitted
    cfg = PlannerConfig(optimizer=optimizer, horizon=15, population=200, elites=20, iterations=5, particles=10)
    network = model.planning_view(torch.float32)
    gaps, value_gaps = [], []
    for index in (40, 80, 120, 160, 240, 280):
        plans = []
        for precision in ("float32", "bfloat16"):
            agent = MPCAgent(model, task, dataclasses.replace(cfg, precision=precision),
                             np.array([-3.0]), np.array([3.0]), torch.Generator().manual_seed(index))
            plans.append(agent.plan(data.obs[index]))
        gaps.append((plans[0][0] - plans[1][0]).abs().item())
        values = rollout_returns(network, task, torch.as_tensor(data.obs[index]), torch.stack(plans),
                                 mode="ts_inf", particles=500, generator=torch.Generator().manual_seed(0))
        value_gaps.append((values[0] - values[1]).item())
    assert np.median(gaps) < 0.3, gaps
    assert max(value_gaps) < 0.5, value_gaps  # returns over 15 steps are up to ~15


@pytest.mark.parametrize("native", [True, False])
def test_auto_precision_takes_bf16_only_where_it_is_native(monkeypatch, native):
    """``auto`` follows the CPU's bf16 support (emulated bf16 matmuls ran at 1.2 GFLOP/s against
    121 in fp32 on an AVX2 EPYC); explicit values are kept, an emulated bf16 with a warning
    naming the key, a native one without."""
    import warnings

    from pets.control import mpc

    monkeypatch.setattr(mpc.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: native)
    cpu = torch.device("cpu")
    assert mpc.planning_dtype("auto", cpu) == (torch.bfloat16 if native else torch.float32)
    assert mpc.planning_dtype("float32", cpu) == torch.float32
    if native:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert mpc.planning_dtype("bfloat16", cpu) == torch.bfloat16
    else:
        with pytest.warns(UserWarning, match="planner.precision=bfloat16"):
            assert mpc.planning_dtype("bfloat16", cpu) == torch.bfloat16


def test_auto_precision_where_bf16_support_is_unknown_or_on_a_gpu(monkeypatch):
    """An ARM CPU (no x86 probes): auto plans in fp32 and an explicit bf16 does not warn (it
    may be native there). A GPU: native from compute capability 8 (Ampere) on."""
    import warnings

    from pets.control import mpc

    monkeypatch.setattr(mpc.platform, "machine", lambda: "aarch64")
    cpu = torch.device("cpu")
    assert mpc.native_bfloat16(cpu) is None
    assert mpc.planning_dtype("auto", cpu) == torch.float32
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert mpc.planning_dtype("bfloat16", cpu) == torch.bfloat16
    monkeypatch.setattr(torch.version, "hip", None)
    for capability, native in (((7, 0), False), ((8, 0), True), ((9, 0), True)):
        monkeypatch.setattr(torch.cuda, "get_device_capability", lambda device=None, c=capability: c)
        assert mpc.native_bfloat16(torch.device("cuda")) is native
        assert mpc.planning_dtype("auto", torch.device("cuda")) == (torch.bfloat16 if native else torch.float32)


def test_auto_precision_is_a_valid_config_value():
    from pathlib import Path

    from pets.config import ConfigError, load_config

    config = Path(__file__).resolve().parents[1] / "configs" / "halfcheetah.yaml"
    assert load_config(config, []).planner.precision == "auto"
    with pytest.raises(ConfigError, match="planner.precision"):
        load_config(config, ["planner.precision=half"])
