"""The whole loop: a smoke run of train.py, determinism, and learning for real."""

import json
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import train
from pets.buffer import ReplayBuffer
from pets.build import build
from pets.config import load_config
from pets.tasks import TASKS, get_task
from pets.trainer import Trainer

CONFIGS = Path(__file__).parents[1] / "configs"


def run_trainer(overrides, tmp_path):
    cfg = load_config(CONFIGS / "debug.yaml", overrides)
    task = get_task(cfg.task)
    trainer = Trainer(cfg, build(cfg, task), tmp_path)
    return trainer, trainer.run()


def test_train_py_smoke(tmp_path):
    assert train.main(["--config", str(CONFIGS / "debug.yaml"), f"run_dir={tmp_path}"]) == 0
    (run_dir,) = tmp_path.iterdir()
    assert run_dir.name.startswith("cartpole_swingup__debug__seed0__")
    rows = [json.loads(line) for line in (run_dir / "trials.jsonl").read_text().splitlines()]
    assert [r["trial"] for r in rows] == [0, 1, 2]
    assert all(r["eval/steps"] == 30 for r in rows)
    assert len(ReplayBuffer.load(run_dir / "buffer.npz")) == 90
    events = EventAccumulator(str(run_dir))
    events.Reload()
    scalars = events.Tags()["scalars"]
    for key in ("eval/return", "model/holdout_nll", "model/train_loss", "time/plan_ms_per_step",
                "model_epoch/train_loss"):
        assert key in scalars, key
    assert [e.step for e in events.Scalars("eval/return")] == [0, 1, 2]
    assert "config/text_summary" in events.Tags()["tensors"]


def test_train_py_rejects_bad_config_with_one_message(tmp_path, capsys):
    assert train.main(["--config", str(CONFIGS / "debug.yaml"), "planner.popsize=3",
                       f"run_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert "planner.popsize" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_same_seed_same_actions(tmp_path):
    first, a = run_trainer(["seed=3"], tmp_path / "a")
    second, b = run_trainer(["seed=3"], tmp_path / "b")
    _, c = run_trainer(["seed=4"], tmp_path / "c")
    actions = [t.parts.buffer.transitions().action for t in (first, second)]
    np.testing.assert_array_equal(actions[0], actions[1])
    assert [r["eval/return"] for r in a] == [r["eval/return"] for r in b]
    assert [r["eval/return"] for r in a] != [r["eval/return"] for r in c]


def test_pets_learns_to_swing_up(tmp_path):
    """A small PETS, 6 trials of 150 steps (~20 s on 2 cores), must swing the pole up.

    A random policy scores about -3 over 150 steps (the pole hangs; exp(-4) per step minus the
    action cost) and an upright pole scores at most about 1 per step; on seeds 0 and 1 this
    setup reached 123 and 120 at trial 6 when it was written.
    """
    _, history = run_trainer([
        "seed=0", "trials=6", "trial_length=150", "model.ensemble_size=3", "model.hidden_size=64",
        "model.num_layers=3", "model.max_epochs=30", "planner.horizon=20", "planner.population=60",
        "planner.elites=6", "planner.iterations=3", "planner.particles=3"], tmp_path)
    random_return = history[0]["eval/return"]
    final = max(r["eval/return"] for r in history[-2:])
    assert random_return < 5
    assert final > 60, [r["eval/return"] for r in history]


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_builtin_task_runs_two_tiny_trials(name, tmp_path):
    trainer, history = run_trainer([f"task={name}", "trials=1", "trial_length=15", "planner.horizon=3",
                                    "planner.population=8", "planner.elites=2", "eval_episodes=2"], tmp_path)
    assert [r["trial"] for r in history] == [0, 1]
    assert all(np.isfinite(r["eval/return"]) for r in history)
    assert np.isfinite(history[-1]["eval/test_return_mean"])
    assert len(trainer.parts.buffer) == sum(r["eval/steps"] for r in history)  # evaluation data is not kept
    if name == "fetch_reach":
        assert "eval/success" in history[-1] and 0 <= history[-1]["eval/test_success_rate"] <= 1


@pytest.mark.parametrize("make_args, expected", [
    (lambda d: ["--config", str(d / "missing.yaml")], "config file not found"),
    (lambda d: ["--config", str(write(d / "bad.yaml", "planner: [unclosed\n"))], "not valid YAML"),
    (lambda d: ["--config", str(write(d / "unknown.yaml", "planner:\n  horizonn: 3\n"))], "'planner.horizonn'"),
    (lambda d: ["--config", str(write(d / "type.yaml", "trials: many\n"))], "'trials'"),
    (lambda d: ["planner.population=10", "planner.elites=20"], "'planner.elites'"),
    (lambda d: ["planner.horizon=0"], "'planner.horizon'"),
    (lambda d: ["task=NoSuchEnv-v0"], "NoSuchEnv-v0"),
], ids=["missing", "malformed", "unknown-key", "wrong-type", "elites>population", "horizon-0", "unknown-env"])
def test_bad_input_is_one_clear_error_and_no_run_directory(tmp_path, capsys, make_args, expected):
    runs = tmp_path / "runs"
    assert train.main([*make_args(tmp_path), f"run_dir={runs}"]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and "deprecat" not in line.lower()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], err
    assert not runs.exists()


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
