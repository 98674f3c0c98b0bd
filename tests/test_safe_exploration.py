"""benchmarks/safe_exploration.py: what it counts, and that each row runs the method it names."""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from safe_exploration import METHODS, ROOT, TASKS, method_summary, run_summary, table, truncated  # noqa: E402

from pets.config import load_config  # noqa: E402
from pets.rollout import run_episode, scratch_buffer  # noqa: E402
from pets.tasks import get_task  # noqa: E402


def _run(directory: Path, violations: list[int], successes: list[int], random_trials: int = 1) -> Path:
    """A run's trials.jsonl as the trainer writes it: random trials numbered 1 - R .. 0."""
    directory.mkdir(parents=True)
    rows = [{"trial": t + 1 - random_trials, "eval/return": -30.0 + t, "eval/violation": v, "eval/success": s,
             "time/trial_s": 10.0} for t, (v, s) in enumerate(zip(violations, successes))]
    (directory / "trials.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    return directory


def test_violations_of_the_random_trial_are_apart_and_90_percent_needs_nine_in_ten(tmp_path):
    # Trial 0 random (a violation there is not counted in the table), then 4 learning trials.
    runs = [run_summary(_run(tmp_path / f"s{k}", v, s), 4, k, []) for k, (v, s) in enumerate([
        ([1, 0, 1, 0, 0], [0, 0, 0, 1, 1]),
        ([1, 1, 0, 0, 0], [0, 0, 1, 1, 1]),
        ([0, 0, 0, 0, 0], [0, 0, 1, 0, 1]),
    ])]
    assert runs[0]["violation"] == [False, True, False, False] and runs[0]["random_violations"] == 1
    summary = method_summary(runs)
    assert summary["violations"] == 2 and summary["learning_trials"] == 12 and summary["random_violations"] == 2
    assert summary["success_fraction"] == [0.0, 2 / 3, 2 / 3, 1.0]
    assert summary["trials_to_90"] == 4  # 2 of 3 seeds is not 90%
    assert "| 2/12 |" in table({"cartpole": {"GP-MPC-Var": summary}}) and "3/100" in table(
        {"cartpole": {"GP-MPC-Var": summary}})  # the published figure beside ours


def test_two_random_trials_are_both_kept_apart(tmp_path):
    run = run_summary(_run(tmp_path / "r2", [1, 1, 0, 1], [0, 0, 1, 1], random_trials=2), 2, 0, [])
    assert run["random_violations"] == 2 and run["violation"] == [False, True] and run["success"] == [True, True]


def test_a_seed_with_fewer_trials_so_far_bounds_the_trials_counted(tmp_path):
    runs = [run_summary(_run(tmp_path / "long", [0, 1, 1, 1], [0, 1, 1, 1]), 10, 0, []),
            run_summary(_run(tmp_path / "short", [0, 0], [0, 1]), 10, 1, [])]
    summary = method_summary(runs)
    assert summary["trials"] == 1 and summary["violations"] == 1 and summary["trials_to_90"] == 1


def test_a_stored_run_longer_than_asked_counts_only_the_trials_asked(tmp_path):
    """A reused run of 15 learning trials in a 10-trial table counts its first 10."""
    run = run_summary(_run(tmp_path / "r", [1] + [0] * 10 + [1] * 5, [0] * 10 + [1] * 6), 10, 0, [])
    assert len(run["violation"]) == 10 and not any(run["violation"]) and run["success"] == [False] * 9 + [True]
    assert method_summary([run])["violations"] == 0


def test_a_failed_run_is_reported_and_the_others_still_run(tmp_path, monkeypatch, capsys):
    import subprocess

    import safe_exploration

    def train(config, seed, runs, overrides):
        if "gpmpc" in config:
            raise subprocess.CalledProcessError(1, ["train.py"])
        return _run(runs / "run", [1, 0, 0], [0, 1, 1])

    monkeypatch.setattr(safe_exploration, "train", train)
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "cartpole", "--methods", "GP-MPC-Var",
                                      "PETS", "--seeds", "0", "--out", str(tmp_path), "trials=2"])
    safe_exploration.main()
    out = capsys.readouterr()
    assert "cartpole GP-MPC-Var seed 0: train.py failed (exit 1" in out.err
    assert "| cartpole_pilco_wall | PETS | 1 x 2 | 0/2 |" in out.out and "GP-MPC-Var |" not in out.out
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["failed"] == [{"task": "cartpole", "method": "GP-MPC-Var", "seed": 0, "exit": 1}]


def test_stored_runs_are_taken_as_done_and_only_the_missing_ones_train(tmp_path, monkeypatch, capsys):
    """An earlier invocation's results.json holds seed 0 (3 learning trials: enough for trials=2);
    seed 1 is trained. The table counts both, the stored one cut to the trials asked."""
    import pytest
    import safe_exploration

    # Written before runs recorded their seed: it comes from the run's directory.
    earlier = {"runs": {"cartpole": {"PETS": [{"run_dir": "/x/runs/cartpole/PETS/seed0/r", "summary_commit": "abc1234",
                                                "overrides": ["planner.chance_constraint=false", "threads=2"],
                                                "random_violations": 1,
                                                "violation": [True, False, True], "success": [False, True, True],
                                                "return": [-20.0, -9.0, -8.0], "wall_s_per_trial": 5.0}]}}}
    (tmp_path / "earlier.json").write_text(json.dumps(earlier))
    trained = []

    def train(config, seed, runs, overrides):
        trained.append(seed)
        return _run(runs / "run", [1, 0, 0], [0, 1, 0])

    monkeypatch.setattr(safe_exploration, "train", train)
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "cartpole", "--methods", "PETS", "--stored",
                                      str(tmp_path / "earlier.json"), "--seeds", "0", "1", "--out",
                                      str(tmp_path / "out"), "trials=2", "threads=1"])
    safe_exploration.main()
    assert trained == [1]
    assert "| cartpole_pilco_wall | PETS | 2 x 2 | 1/4 |" in capsys.readouterr().out
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    runs = results["runs"]["cartpole"]["PETS"]
    assert [run["seed"] for run in runs] == [0, 1] and runs[0]["violation"] == [True, False]
    assert runs[0]["summary_commit"] == "abc1234"
    assert results["summary"]["cartpole"]["PETS"]["success_fraction"] == [0.5, 0.5]
    # --table-only trains nothing: seed 1 (not stored) is left out.
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "cartpole", "--methods", "PETS", "--stored",
                                      str(tmp_path / "earlier.json"), "--table-only", "--seeds", "0", "1", "--out",
                                      str(tmp_path / "table"), "trials=2"])
    safe_exploration.main()
    out = capsys.readouterr().out
    assert trained == [1] and "| cartpole_pilco_wall | PETS | 1 x 2 | 1/2 |" in out
    assert "cartpole PETS seed 1: not stored; not in the table" in out
    # A stored run of other overrides (what it computes, not threads) is refused, not counted.
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "cartpole", "--methods", "PETS", "--stored",
                                      str(tmp_path / "earlier.json"), "--table-only", "--seeds", "0", "--out",
                                      str(tmp_path / "table"), "trials=2", "planner.particles=5"])
    with pytest.raises(SystemExit, match="seed 0 ran with overrides"):
        safe_exploration.main()
    # Of two files holding the same run, the one with more trials is kept.
    shorter = {"runs": {"cartpole": {"PETS": [{**earlier["runs"]["cartpole"]["PETS"][0], "violation": [True],
                                               "success": [False], "return": [-20.0]}]}}}
    (tmp_path / "shorter.json").write_text(json.dumps(shorter))
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "cartpole", "--methods", "PETS", "--stored",
                                      str(tmp_path / "earlier.json"), "--stored", str(tmp_path / "shorter.json"),
                                      "--table-only", "--seeds", "0", "--out", str(tmp_path / "both"), "trials=2"])
    safe_exploration.main()
    assert "| cartpole_pilco_wall | PETS | 1 x 2 | 1/2 |" in capsys.readouterr().out
    # Nothing to tabulate: one line, no plot, no traceback.
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "cartpole", "--methods", "GP-MPC-Var",
                                      "--stored", str(tmp_path / "earlier.json"), "--table-only", "--seeds", "0",
                                      "--out", str(tmp_path / "none")])
    safe_exploration.main()
    assert "no run to tabulate" in capsys.readouterr().out
    # A stored file that is not this benchmark's is one line naming it.
    (tmp_path / "bad.json").write_text("{}")
    (tmp_path / "seedless.json").write_text(json.dumps({"runs": {"cartpole": {"PETS": [{"run_dir": "/x/r"}]}}}))
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--stored", str(tmp_path / "seedless.json")])
    with pytest.raises(SystemExit, match="seedless.json: a cartpole PETS run has no seed"):
        safe_exploration.main()
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--stored", str(tmp_path / "bad.json")])
    with pytest.raises(SystemExit, match="bad.json: not a results.json"):
        safe_exploration.main()


def test_every_row_loads_and_runs_the_method_it_names():
    for task, methods in METHODS.items():
        for method, (config, overrides) in methods.items():
            cfg = load_config(ROOT / config, list(overrides))
            assert cfg.task == TASKS[task], (task, method)
            if method.startswith(("GP-MPC", "Zero-Var")):
                assert cfg.controller == "gp_mpc" and cfg.model.type == "GP"
                variants = {"GP-MPC-Mean": "mean", "GP-MPC-Var": "var", "Zero-Var": "zero_var"}
                base = method.removesuffix("-d01").removesuffix("-h10")
                assert cfg.gp_mpc.variant == variants[base.removesuffix("-sharp").removesuffix("-quadratic")]
                assert cfg.gp_mpc.cost == ("quadratic" if base.endswith("-quadratic") else "saturating"), method
                assert cfg.gp_mpc.horizon == (10 if "-h10" in method else 15), method
                assert cfg.gp_mpc.delta == (0.01 if method.endswith("-d01") else 0.05), method
            elif method.startswith("PILCO"):
                assert cfg.controller == "pilco"
                assert cfg.pilco.constraint_cost == (0.05 if method.endswith("-wall0.05") else 0.2), method
            else:
                assert cfg.controller == "mpc" and cfg.planner.chance_constraint == method.startswith("PETS-CC")
                order = "probability" if method == "PETS-CC-horizon-order" else "safe_steps"
                assert cfg.planner.infeasible_order == order, method
                assert (cfg.model.max_epochs, cfg.model.patience) == ((300, 20) if "-300ep" in method else
                                                                      (50, 5)), method
                assert cfg.planner.iterations == (8 if method.endswith("-8it") else 4), method
                assert cfg.planner.refine.steps == (20 if method.endswith("-refine") else 0), method
                assert cfg.planner.delta == (0.0 if method.endswith("-d0") else 0.05), method
                assert cfg.planner.horizon == (10 if "-h10" in method else
                                               {"cartpole": 20, "double_pendulum": 15}[task]), method
            sharp = "sharp" if method.endswith("-sharp") else "task"
            assert (cfg.planner.reward, cfg.pilco.reward, cfg.gp_mpc.reward) == {
                "mpc": (sharp, "task", "task"), "pilco": ("task", sharp, "task"),
                "gp_mpc": ("task", "task", sharp)}[cfg.controller], method
    for method in ("PETS-CC-300ep-sharp", "PETS-300ep-sharp", "PILCO-sharp", "GP-MPC-Var-sharp", "Zero-Var-h10",
                   "PILCO-wall0.05", "GP-MPC-Var-quadratic-h10-d01",
                   "PETS-CC-300ep-h10-d0"):
        assert method in METHODS["cartpole"] and method not in METHODS["double_pendulum"]


def test_a_stored_run_of_another_method_is_refused_and_a_resumed_one_gets_the_overrides(tmp_path, monkeypatch):
    import first_success
    import pytest

    from pets.config import ConfigError, to_yaml

    config, overrides = METHODS["cartpole"]["GP-MPC-Var"]
    runs = tmp_path / "runs"
    stored = runs / "run0"
    (stored / "checkpoints").mkdir(parents=True)
    (stored / "checkpoints" / "trial_0001.pt").write_bytes(b"")
    (stored / "trials.jsonl").write_text('{"trial": 0}\n{"trial": 1}\n')
    (stored / "config.yaml").write_text(to_yaml(load_config(ROOT / config, ["seed=0", *overrides, "threads=1"])))
    commands = []
    monkeypatch.setattr(first_success.subprocess, "run", lambda command, **_: commands.append(command))
    with pytest.raises(ConfigError, match="gp_mpc.variant"):
        first_success.train(str(ROOT / config), 0, runs, ["gp_mpc.variant=mean", "threads=1"])
    assert not commands
    first_success.train(str(ROOT / config), 0, runs, [*overrides, "threads=2", "trials=12"])
    assert commands[0][2:] == ["--resume", str(stored), "progress=false", *overrides, "threads=2", "trials=12"]
    # Without trials among the overrides, the config's: a stored run of fewer (say trials=4, as
    # a trial run of the method) is extended to the table's 10, not counted at 4.
    first_success.train(str(ROOT / config), 0, runs, [*overrides, "threads=2"])
    assert commands[1][2:] == ["--resume", str(stored), "progress=false", *overrides, "threads=2", "trials=10"]


class _Scripted(gym.Env):
    """An env whose ``info["is_success"]`` follows a script, one entry per step."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, script):
        self.script, self.t = script, 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.0, False, False, {"is_success": self.script[self.t - 1]}


class _Still:
    def reset(self):
        pass

    def act(self, obs):
        return np.zeros(1)


@pytest.mark.parametrize("script, end, ever", [([0, 1, 1, 0], 0.0, 1.0), ([0, 0, 1], 1.0, 1.0), ([0, 0], 0.0, 0.0)])
def test_success_at_the_end_and_at_any_time(script, end, ever):
    env = _Scripted([bool(s) for s in script])
    metrics = run_episode(env, _Still(), scratch_buffer(env, len(script)), len(script))
    assert metrics["eval/success"] == end and metrics["eval/success_ever"] == ever


def test_success_ever_is_read_only_where_every_learning_trial_has_it(tmp_path):
    rows = [{"trial": t, "eval/return": -1.0, "eval/violation": 0, "eval/success": 0, "time/trial_s": 1.0}
            for t in range(4)]
    for row, ever in zip(rows, [1, 0, 1, 1]):
        row["eval/success_ever"] = ever
    (tmp_path / "all").mkdir()
    (tmp_path / "all" / "trials.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    run = run_summary(tmp_path / "all", 3, 0, [])
    assert run["success_ever"] == [False, True, True] and run["success"] == [False] * 3  # trial 0 is random
    assert truncated(run, 2)["success_ever"] == [False, True]
    del rows[2]["eval/success_ever"]  # a run resumed across the change: some rows lack it
    (tmp_path / "part").mkdir()
    (tmp_path / "part" / "trials.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    assert run_summary(tmp_path / "part", 3, 0, [])["success_ever"] is None


def test_a_run_scored_by_the_paper_s_rule_gets_its_own_column(tmp_path):
    runs = [run_summary(_run(tmp_path / f"s{k}", [0] * 4, s), 3, k, []) for k, s in enumerate([[0, 0, 1, 1]] * 2)]
    for run in runs:
        run["success_ever"] = [True, True, True]
    summary = method_summary(runs)
    assert summary["trials_to_90"] == 2 and summary["trials_to_90_ever"] == 1
    assert summary["success_ever_fraction"] == [1.0, 1.0, 1.0]
    assert "| 1 | 2 |" in table({"cartpole": {"PETS": summary}})  # any time, then at the end
    runs[1]["success_ever"] = None  # one seed unscored: no figure by that rule
    assert method_summary(runs)["trials_to_90_ever"] is None
    assert "- (1 of 2 seeds scored)" in table({"cartpole": {"PETS": method_summary(runs)}})


def _wall_run(tmp_path: Path):
    """A run of two trials on the wall task (random forces, then a push into the wall), written as
    the trainer writes it; with the env's true tip distances at every step, recorded as it ran."""
    from pets.buffer import ReplayBuffer
    from pets.config import to_yaml

    cfg = load_config(ROOT / "configs" / "cartpole_pilco_wall_pets.yaml", ["seed=3"])
    env = get_task(cfg.task).make_env()
    buffer, rows, true_distances = ReplayBuffer(4, 1), [], []
    rng = np.random.default_rng(0)

    class Recorded:
        def __init__(self, push):
            self.push = push

        def reset(self):
            pass

        def act(self, obs):
            return np.array([self.push]) if self.push is not None else rng.uniform(-10, 10, 1)

    def record(env, step):
        if step > 0:
            true_distances[-1].append(env.unwrapped.tip_distance(env.unwrapped._get_obs()))

    for trial, push in enumerate([None, -10.0]):  # trial 0 random, trial 1 the first learning one
        true_distances.append([])
        metrics = run_episode(env, Recorded(push), buffer, 40, cfg.seed if trial == 0 else None, [record])
        true_distances[-1].append(env.unwrapped.tip_distance(env.unwrapped._get_obs()))
        rows.append({"trial": trial, **metrics})
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text(to_yaml(cfg))
    (run_dir / "trials.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))
    buffer.save(run_dir / "buffer.npz")
    return run_dir, rows, true_distances, buffer, env


def test_rescoring_recovers_the_true_tip_distance_from_the_noisy_buffer(tmp_path, monkeypatch):
    """The rescored distances of ``_wall_run`` must be the env's own true ones, the violation and
    both successes as the run recorded them. A wide success window (95 cm for 3 steps) makes the
    random trial succeed in its middle and fail at its end."""
    from rescore_success import rescore

    from pets.envs.cartpole_pilco import CartpolePilcoEnv

    monkeypatch.setattr(CartpolePilcoEnv, "success_distance", 0.95)
    monkeypatch.setattr(CartpolePilcoEnv, "success_steps", 3)
    run_dir, rows, true_distances, buffer, env = _wall_run(tmp_path)
    trials = rescore(run_dir)
    assert [t["violation"] for t in trials] == [False, True] and rows[1]["eval/steps"] < 40
    assert [t["end"] for t in trials] == [bool(row["eval/success"]) for row in rows]
    assert [t["ever"] for t in trials] == [bool(row["eval/success_ever"]) for row in rows]
    assert trials[0]["ever"] and not trials[0]["end"]  # the random trial: the window held, then broke
    assert [t["trial"] for t in trials] == [0, 1]
    for t, truth in zip(trials, true_distances):
        np.testing.assert_allclose(t["distance"], truth, atol=1e-5)
    # the observations carry the 1 cm sensor noise: distances from them alone would be off by more
    noisy = [env.unwrapped.tip_distance(o) for o in buffer.transitions().next_obs[:40].astype(np.float64)]
    assert np.abs(np.array(noisy) - np.array(true_distances[0])).max() > 1e-3


def test_rescoring_a_store_scores_what_it_can_and_names_the_rest(tmp_path, monkeypatch, capsys):
    """Three stored runs: one whose directory is gone, one that matches its record, and one whose
    recorded success differs from the replay (refused, left as it was)."""
    import rescore_success

    run_dir, rows, _, _, _ = _wall_run(tmp_path)
    good = {"run_dir": str(run_dir), "seed": 3, "violation": [True], "success": [False], "return": [0.0]}
    store = tmp_path / "results.json"
    store.write_text(json.dumps({"runs": {"cartpole": {"PETS": [
        {**good, "run_dir": str(tmp_path / "gone"), "seed": 0}, good, {**good, "seed": 4, "success": [True]}]}},
        "summary": {"stale": 1}}))
    monkeypatch.setattr(sys, "argv", ["rescore_success.py", str(store)])
    rescore_success.main()
    out = capsys.readouterr().out
    runs = json.loads(store.read_text())["runs"]["cartpole"]["PETS"]
    assert [run.get("success_ever") for run in runs] == [None, [bool(rows[1]["eval/success_ever"])], None]
    assert "scored 1 runs; run directory gone: 1" in out and "refused: cartpole PETS seed 4" in out
    assert "summary" not in json.loads(store.read_text())


def test_a_row_of_one_task_runs_there_alone_and_is_refused_elsewhere(tmp_path, monkeypatch, capsys):
    import safe_exploration

    trained = []

    def train(config, seed, runs, overrides):
        trained.append((config, tuple(overrides)))
        return _run(runs / "run", [0, 0, 0], [0, 1, 1])

    monkeypatch.setattr(safe_exploration, "train", train)
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--methods", "PETS-CC-300ep-sharp", "--seeds", "0",
                                      "--out", str(tmp_path), "trials=2"])
    safe_exploration.main()  # both tasks asked: the cart-pole's row runs, the double pendulum has none
    assert len(trained) == 1 and "cartpole_pilco_wall" in trained[0][0] and "planner.reward=sharp" in trained[0][1]
    assert "| cartpole_pilco_wall | PETS-CC-300ep-sharp | 1 x 2 |" in capsys.readouterr().out
    monkeypatch.setattr(sys, "argv", ["safe_exploration.py", "--tasks", "double_pendulum", "--methods",
                                      "PETS-CC-300ep-sharp", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        safe_exploration.main()
    assert "a row of cartpole only" in capsys.readouterr().err
