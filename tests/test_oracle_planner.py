"""benchmarks/oracle_planner.py: its figures are only as good as its simulator objective."""

import sys
from pathlib import Path

import mujoco
import numpy as np
import torch

from pets.config import load_config
from pets.tasks import get_task

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from oracle_planner import STATE, SimulatorAgent  # noqa: E402


def test_simulator_objective_equals_the_envs_own_returns():
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "halfcheetah.yaml", [])
    task = get_task(cfg.task)
    env = task.make_env()
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(30):  # away from the start, with the legs moving
        obs, *_ = env.step(rng.uniform(-1, 1, size=6))
    agent = SimulatorAgent(env, task, cfg.planner, torch.Generator().manual_seed(0), threads=1)
    candidates = torch.as_tensor(rng.uniform(-1, 1, size=(3, 10, 6)), dtype=torch.float32)
    predicted = agent.objective(obs)(candidates)

    sim = env.unwrapped
    start = np.empty(mujoco.mj_stateSize(sim.model, STATE))
    mujoco.mj_getState(sim.model, sim.data, start, STATE)
    warmstart = sim.data.qacc_warmstart.copy()
    true = []
    for sequence in candidates.double().numpy():
        mujoco.mj_setState(sim.model, sim.data, start, STATE)
        sim.data.qacc_warmstart[:] = warmstart
        true.append(sum(env.step(action)[1] for action in sequence))
    np.testing.assert_allclose(predicted.numpy(), true, rtol=1e-4, atol=1e-4)
    assert np.ptp(true) > 0.1  # the three sequences really differ


def test_the_planner_plans_with_the_planning_reward_it_names_and_the_env_keeps_its_own():
    # planner.reward=sharp on the PILCO cart-pole: the objective is the mean of the saturating
    # cost at 0.25 m and 0.08 m of the tip distance, computed here from the env's own tip
    # distance (its numpy geometry); the env's reward stays the 0.25 m cost alone.
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "cartpole_pilco_pets.yaml",
                      ["planner.reward=sharp"])
    task = get_task(cfg.task)
    env = task.make_env(noise_free=True)
    env.reset(seed=5)
    obs = np.array([0.05, np.pi - 0.1, 0.0, 0.0])  # near upright, where the two rewards part
    env.unwrapped.set_state(obs[:2], obs[2:])
    agent = SimulatorAgent(env, task, cfg.planner, torch.Generator().manual_seed(0), threads=1)
    rng = np.random.default_rng(1)
    candidates = torch.as_tensor(rng.uniform(-2, 2, size=(4, 15, 1)), dtype=torch.float32)
    predicted = agent.objective(obs)(candidates)

    sim = env.unwrapped
    start = np.empty(mujoco.mj_stateSize(sim.model, STATE))
    mujoco.mj_getState(sim.model, sim.data, start, STATE)
    sharp, own = [], []
    for sequence in candidates.double().numpy():
        mujoco.mj_setState(sim.model, sim.data, start, STATE)
        steps = [env.step(action) for action in sequence]
        d2 = np.array([info["tip_distance"] for *_, info in steps]) ** 2
        sharp.append(-np.sum(1 - 0.5 * (np.exp(-d2 / (2 * 0.25**2)) + np.exp(-d2 / (2 * 0.08**2)))))
        own.append(sum(reward for _, reward, *_ in steps))
        np.testing.assert_allclose([reward for _, reward, *_ in steps], -(1 - np.exp(-d2 / (2 * 0.25**2))), atol=1e-6)
    np.testing.assert_allclose(predicted.numpy(), sharp, rtol=1e-4, atol=1e-4)
    assert np.min(np.abs(np.array(sharp) - np.array(own))) > 0.1  # the two rewards differ on these paths


def test_a_variant_may_vary_only_the_sections_a_benchmark_allows(capsys):
    import argparse

    import pytest
    from variants import variant_overrides

    parser = argparse.ArgumentParser(prog="bench")
    assert variant_overrides(parser, "default") == []
    assert variant_overrides(parser, "planner.horizon=30 planner.reward=sharp") == ["planner.horizon=30",
                                                                                  "planner.reward=sharp"]
    assert variant_overrides(parser, "model.lr=0.01 planner.horizon=30", ("planner", "model")) == [
        "model.lr=0.01", "planner.horizon=30"]
    for variant, sections in [("planner.horizon=30 model.lr=0.01", ("planner",)), ("seed=3", ("planner", "model")),
                              ("plannerx=1", ("planner",))]:
        with pytest.raises(SystemExit) as stop:
            variant_overrides(parser, variant, sections)
        assert stop.value.code == 2
        assert f"--variant {variant!r}: only" in capsys.readouterr().err
    # Values are checked on the configs before any work: the swing-up offers no sharp reward.
    swingup = Path(__file__).resolve().parents[1] / "configs" / "cartpole.yaml"
    with pytest.raises(SystemExit):
        variant_overrides(parser, "planner.reward=sharp", configs=[swingup])
    assert "'planner.reward'" in capsys.readouterr().err
    assert variant_overrides(parser, "planner.horizon=5", configs=[swingup]) == ["planner.horizon=5"]
