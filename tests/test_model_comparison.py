"""benchmarks/model_comparison.py: which runs it compares under one label."""

import argparse
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from model_comparison import load_runs  # noqa: E402


def _train_run(directory: Path, seed: int, returns: list[float]) -> Path:
    directory.mkdir(parents=True)
    (directory / "config.yaml").write_text(f"task: cartpole_swingup\nseed: {seed}\n")
    (directory / "trials.jsonl").write_text(
        "".join(json.dumps({"trial": t, "eval/return": r}) + "\n" for t, r in enumerate(returns)))
    return directory


def test_a_train_run_directory_and_a_learning_curve_output_load_alike(tmp_path):
    parser = argparse.ArgumentParser()
    single = _train_run(tmp_path / "resumed", seed=4, returns=[-3.0, 20.0, 160.0])
    (tmp_path / "curve").mkdir()
    (tmp_path / "curve" / "results.json").write_text(json.dumps(
        {"runs": [{"seed": 1, "run_dir": "elsewhere", "trials": [{"trial": 0, "eval/return": 1.0}]}]}))
    (run,) = load_runs(single, parser)
    assert run == {"seed": 4, "run_dir": str(single),
                   "trials": [{"trial": 0, "eval/return": -3.0}, {"trial": 1, "eval/return": 20.0},
                              {"trial": 2, "eval/return": 160.0}]}
    assert [r["seed"] for r in load_runs(tmp_path / "curve", parser)] == [1]
    with pytest.raises(SystemExit):  # neither kind: one line from argparse, not a traceback
        load_runs(tmp_path, parser)
