"""benchmarks/model_comparison.py: which runs it compares under one label."""

import argparse
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from model_comparison import load_label, load_runs  # noqa: E402


def _train_run(directory: Path, seed: int, returns: list[float]) -> Path:
    directory.mkdir(parents=True)
    (directory / "config.yaml").write_text(f"task: cartpole_swingup\nseed: {seed}\n")
    (directory / "trials.jsonl").write_text(
        "".join(json.dumps({"trial": t, "eval/return": r}) + "\n" for t, r in enumerate(returns)) + "\n")
    return directory


def _curve(directory: Path, runs: list[dict]) -> Path:
    directory.mkdir(parents=True)
    (directory / "results.json").write_text(json.dumps({"runs": runs}))
    return directory


def test_a_train_run_directory_and_a_learning_curve_output_load_alike(tmp_path):
    parser = argparse.ArgumentParser()
    single = _train_run(tmp_path / "resumed", seed=4, returns=[-3.0, 20.0, 160.0])
    (run,) = load_runs(single, parser)  # the trailing blank line is skipped
    assert run == {"seed": 4, "run_dir": str(single.resolve()),
                   "trials": [{"trial": 0, "eval/return": -3.0}, {"trial": 1, "eval/return": 20.0},
                              {"trial": 2, "eval/return": 160.0}]}
    # A learning_curve output whose run was resumed after results.json was written: the run's
    # own trials.jsonl (three trials) wins over the stale copy (one trial).
    curve = _curve(tmp_path / "curve", [{"seed": 4, "run_dir": str(single), "trials": [{"trial": 0}]},
                                        {"seed": 1, "run_dir": str(tmp_path / "gone"),
                                         "trials": [{"trial": 0, "eval/return": 1.0}]}])
    fresh, kept = load_runs(curve, parser)
    assert len(fresh["trials"]) == 3 and kept["trials"] == [{"trial": 0, "eval/return": 1.0}]
    with pytest.raises(SystemExit):  # neither kind: one line from argparse, not a traceback
        load_runs(tmp_path, parser)
    with pytest.raises(SystemExit):  # a results.json of another benchmark's shape
        load_runs(_curve(tmp_path / "other", [{"seed": 0}]), parser)


def test_a_label_joins_directories_and_refuses_a_seed_twice(tmp_path):
    parser = argparse.ArgumentParser()
    zero = _train_run(tmp_path / "zero", seed=0, returns=[1.0, 2.0])
    one = _curve(tmp_path / "one", [{"seed": 1, "run_dir": "elsewhere", "trials": [{"trial": 0}]}])
    label, runs = load_label(f"VIN={zero},{one}", parser)
    assert label == "VIN" and sorted(runs) == [0, 1] and runs[0]["run_dir"] == str(zero.resolve())
    with pytest.raises(SystemExit):
        load_label(f"VIN={zero},{zero}", parser)
    with pytest.raises(SystemExit):
        load_label(str(zero), parser)  # no label
