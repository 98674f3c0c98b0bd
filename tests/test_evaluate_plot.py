"""pets.evaluate on a trained run's checkpoint, and pets.plot over seeds."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import train
from pets import evaluate, plot

DEBUG = Path(__file__).parents[1] / "configs" / "debug.yaml"


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    assert train.main(["--config", str(DEBUG), f"run_dir={out}", "progress=false", "video_every=0"]) == 0
    (run_dir,) = out.iterdir()
    return run_dir


def test_evaluate_reports_mean_and_std_and_writes_a_video(trained_run, tmp_path, capsys, offscreen_rendering):
    video = tmp_path / "episode.mp4"
    assert evaluate.main([str(trained_run), "--episodes", "3", "--video", str(video),
                          "--json", str(tmp_path / "eval.json")]) == 0
    out = capsys.readouterr().out
    summary = json.loads((tmp_path / "eval.json").read_text())
    assert summary["trained_trials"] == 2 and summary["checkpoint"] == "trial_0002.pt"
    returns = np.array(summary["returns"])
    assert len(returns) == 3
    assert summary["return_mean"] == pytest.approx(returns.mean())
    assert summary["return_std"] == pytest.approx(returns.std())
    assert f"{returns.mean():.2f} +- {returns.std():.2f}" in out
    import imageio.v2 as imageio

    frames = imageio.mimread(video)
    assert len(frames) == 30 and frames[0].shape == (120, 160, 3)
    # Same checkpoint, same seeds: the same returns.
    again = evaluate.evaluate(trained_run, episodes=3)
    assert again["returns"] == summary["returns"]


def test_evaluate_plans_under_planner_overrides_and_refuses_other_keys(trained_run, capsys):
    """The trained model under another planner: a horizon of 1 plans differently (other returns
    from the same seeds); a model key cannot change at evaluation."""
    base = evaluate.evaluate(trained_run, episodes=2)
    short = evaluate.evaluate(trained_run, episodes=2, overrides=["planner.horizon=1"])
    assert short["returns"] != base["returns"]
    assert "agent" not in base  # the planner reports nothing of its own without refinement
    refined = evaluate.evaluate(trained_run, episodes=2, overrides=["planner.refine.steps=2"])
    fractions = refined["agent"]["planner/refined_fraction"]  # the agent's report, per episode
    assert len(fractions) == 2 and all(0 <= f <= 1 for f in fractions)
    assert refined["agent_mean"]["planner/refined_fraction"] == pytest.approx(np.mean(fractions))
    assert len(refined["agent"]["planner/refine_return_gain"]) == 2
    assert evaluate.main([str(trained_run), "--episodes", "1", "model.hidden_size=8"]) == 2
    assert "only planner.*, threads" in capsys.readouterr().err
    assert evaluate.main([str(trained_run), "--episodes", "1", "planner.horizn=3"]) == 2
    assert "planner.horizn" in capsys.readouterr().err


def test_evaluate_without_a_checkpoint_is_one_error(tmp_path, capsys):
    (tmp_path / "config.yaml").write_text(DEBUG.read_text())
    assert evaluate.main([str(tmp_path)]) == 2
    assert "no usable checkpoint" in capsys.readouterr().err


def fake_run(folder: Path, seed: int, returns: list[float], horizon: int = 5) -> Path:
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump({"task": "cartpole_swingup", "name": "cartpole",
                                                        "seed": seed, "planner": {"horizon": horizon}}))
    rows = [{"trial": t, "eval/return": r, "time/env_steps": 200 * (t + 1)} for t, r in enumerate(returns)]
    (folder / "trials.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    return folder


def test_plot_groups_seeds_and_draws_mean_and_spread(tmp_path, capsys):
    fake_run(tmp_path / "sweep" / "a", 0, [0.0, 10.0, 20.0])
    fake_run(tmp_path / "sweep" / "b", 1, [2.0, 14.0, 40.0, 50.0])  # one trial further: cut to 3
    fake_run(tmp_path / "other", 0, [1.0, 1.0, 1.0], horizon=9)
    groups = plot.group_runs(plot.find_runs([tmp_path / "sweep", tmp_path / "other"]))
    assert sorted(groups) == ["cartpole_swingup / cartpole planner.horizon=5",
                              "cartpole_swingup / cartpole planner.horizon=9"]
    steps, mean, low, high = plot.curve(groups["cartpole_swingup / cartpole planner.horizon=5"], "eval/return")
    np.testing.assert_allclose(steps, [200, 400, 600])
    np.testing.assert_allclose(mean, [1.0, 12.0, 30.0])
    np.testing.assert_allclose(low, [0.0, 10.0, 20.0])
    np.testing.assert_allclose(high, [2.0, 14.0, 40.0])
    out = tmp_path / "curves.png"
    assert plot.main([str(tmp_path / "sweep"), str(tmp_path / "other"), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "2 runs, final eval/return 30.00" in capsys.readouterr().out
    assert plot.main([str(tmp_path / "missing")]) == 2


def test_trained_planner_pools_every_run_s_episodes_per_variant(trained_run, tmp_path, monkeypatch, capsys):
    """benchmarks/trained_planner.py: each variant runs the same episodes (env seeds) of every run;
    its row's figures are the means over all of them, and the default variant is the run's own."""
    import sys

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import trained_planner

    monkeypatch.setattr(sys, "argv", ["trained_planner.py", str(trained_run), str(trained_run), "--episodes", "2",
                                      "--variant", "default", "--variant", "planner.horizon=1", "--threads", "1",
                                      "--out", str(tmp_path)])
    trained_planner.main()
    rows = json.loads((tmp_path / "trained_planner.json").read_text())["rows"]
    assert [row["variant"] for row in rows] == ["default", "planner.horizon=1"]
    for row in rows:
        returns = [r for run in row["runs"] for r in run["returns"]]
        assert row["episodes"] == 4 and row["return_mean"] == pytest.approx(np.mean(returns))
    assert rows[0]["runs"][0]["returns"] == evaluate.evaluate(trained_run, episodes=2)["returns"]
    assert rows[1]["runs"][0]["returns"] != rows[0]["runs"][0]["returns"]
    assert "planner.horizon=1" in capsys.readouterr().out


def test_refine_gain_reports_the_agent_s_own_gain_per_state(trained_run, tmp_path, monkeypatch, capsys):
    """benchmarks/refine_gain.py: one gain per state where both plans were feasible (all of them on
    an unconstrained task), summarised as their mean; and the same figures on a second run."""
    import sys

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import refine_gain

    argv = ["refine_gain.py", str(trained_run), "--lr", "0.01", "0.05", "--steps", "2", "--out", str(tmp_path)]
    monkeypatch.setattr(sys, "argv", argv)
    refine_gain.main()
    rows = json.loads((tmp_path / "refine_gain.json").read_text())["rows"]
    assert [row["lr"] for row in rows] == [0.01, 0.05]
    for row in rows:
        assert len(row["gains"]) == row["states"] == 23  # a buffer of 3 x 30 steps: every 4th of its 90
        assert row["mean"] == pytest.approx(np.mean(row["gains"]))
        assert row["positive"] == pytest.approx(np.mean(np.array(row["gains"]) > 0))
    assert rows[0]["gains"] != rows[1]["gains"]
    refine_gain.main()
    assert json.loads((tmp_path / "refine_gain.json").read_text())["rows"] == rows
