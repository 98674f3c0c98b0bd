"""Two (or more) dynamics models under the same planner, side by side: learning and multi-step accuracy.

    python benchmarks/model_comparison.py --runs VIN=OUT_VIN MLP=OUT_MLP --threshold 150 \
        --window 11 15 --out benchmarks/out/vin_vs_mlp

Each ``OUT_*`` is a ``benchmarks/learning_curve.py`` output (its ``results.json``: one run per
seed) or a ``train.py`` run directory, or several of either joined by commas (seeds run side
by side, or a run continued with ``--resume``). Per label and seed: the mean return over
``--window``, the first trial whose return reaches ``--threshold``, the first trial the env
counts as a success (where it reports ``eval/success``), and the open-loop k-step return error of the run's final model
(``benchmarks/model_horizon_error.py``) on the same held-out episodes for every label: the
last trial of each label's run of that seed (no model saw another run's trials, and its own
last trial came after its last fit). The error is the members' average's mean absolute error
relative to the magnitude of the mean true k-step return. Prints a table; writes ``OUT/comparison.json``
and, with matplotlib, ``OUT/returns.png`` (return per trial, every seed, per label).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.plot import load_run  # noqa: E402


def load_runs(directory: Path, parser: argparse.ArgumentParser) -> list[dict]:
    """The runs in ``directory``: a ``learning_curve.py`` output (its ``results.json``, one run per
    seed) or a single ``train.py`` run directory (``trials.jsonl``, its seed from ``config.yaml``),
    so that seeds run side by side, or a run continued with ``--resume``, compare as one label.
    A run's trials are read from its directory's ``trials.jsonl`` where it is there (a run resumed
    after ``results.json`` was written has more), else from ``results.json``."""
    if (directory / "results.json").is_file():
        runs = json.loads((directory / "results.json").read_text()).get("runs")
        if not isinstance(runs, list) or not all(isinstance(run, dict) and {"seed", "run_dir", "trials"} <= set(run)
                                                 for run in runs):
            parser.error(f"{directory / 'results.json'}: not a learning_curve.py output (runs with seed, "
                         "run_dir and trials)")
        loaded = []
        for run in runs:
            run_dir = Path(run["run_dir"]).resolve()
            trials = load_run(run_dir)[1] if (run_dir / "trials.jsonl").is_file() else run["trials"]
            loaded.append({**run, "run_dir": str(run_dir), "trials": trials})
        return loaded
    if (directory / "trials.jsonl").is_file() and (directory / "config.yaml").is_file():
        config, trials = load_run(directory)
        return [{"seed": int(config["seed"]), "run_dir": str(directory.resolve()), "trials": trials}]
    parser.error(f"{directory}: neither a learning_curve.py output (results.json) nor a train.py run "
                 "directory (trials.jsonl and config.yaml)")


def load_label(item: str, parser: argparse.ArgumentParser) -> tuple[str, dict[int, dict]]:
    """``LABEL=DIR[,DIR...]`` -> the label and its runs by seed (a seed twice is an error)."""
    label, _, directories = item.partition("=")
    if not label or not directories:
        parser.error(f"--runs {item!r}: expected LABEL=DIRECTORY[,DIRECTORY...]")
    runs = {}
    for directory in map(Path, directories.split(",")):
        for run in load_runs(directory, parser):
            if run["seed"] in runs:
                parser.error(f"--runs {item!r}: seed {run['seed']} appears twice")
            runs[run["seed"]] = run
    return label, runs


def first_trial(rows: list[dict], test) -> int | None:
    return next((row["trial"] for row in rows if row["trial"] >= 1 and test(row)), None)


def horizon_errors(run: str, episodes: list[str], horizons: list[int], stride: int) -> dict[int, float]:
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, str(ROOT / "benchmarks" / "model_horizon_error.py"), "--run", run,
                        "--episodes-of", *episodes, "--horizons", *map(str, horizons), "--stride", str(stride),
                        "--out", out],
                       check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        rows = json.loads((Path(out) / "model_horizon_error.json").read_text())["rows"]
    return {row["k"]: 100 * row["average_abs_error"] / max(abs(row["true_return_mean"]), 1e-9)
            for row in rows if row["precision"] == "float32"}


def plot(table: list[dict], out: Path, threshold: float | None) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install -e '.[plot]'): no plot written")
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    colours = {}
    for row in table:
        first = row["label"] not in colours  # one legend entry per label
        colour = colours.setdefault(row["label"], f"C{len(colours)}")
        ax.plot(range(len(row["returns"])), row["returns"], color=colour, alpha=0.8, marker=".",
                label=row["label"] if first else None)
    if threshold is not None:
        ax.axhline(threshold, color="grey", linestyle=":", linewidth=1)
    ax.set_xlabel("trial (0: random actions)")
    ax.set_ylabel("return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", required=True,
                        help="LABEL=DIR[,DIR...], each a learning_curve.py output or a train.py run directory")
    parser.add_argument("--threshold", type=float, default=None, help="a return to reach (first trial at or above)")
    parser.add_argument("--window", type=int, nargs=2, default=[11, 15])
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 10, 20, 30])
    parser.add_argument("--stride", type=int, default=5, help="an open-loop start every this many steps")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "model_comparison")
    args = parser.parse_args()
    labelled = {}
    for item in args.runs:
        label, runs = load_label(item, parser)
        if label in labelled:
            parser.error(f"--runs: label {label!r} appears twice")
        labelled[label] = runs
    seeds = sorted(set.intersection(*(set(runs) for runs in labelled.values())))
    for label, runs in labelled.items():
        if set(runs) - set(seeds):
            print(f"{label}: seeds {sorted(set(runs) - set(seeds))} left out (not run for every label)")
    if not seeds:
        parser.error("no seed was run for every label")
    table = []
    for seed in seeds:
        episodes = [labelled[label][seed]["run_dir"] for label in labelled]
        for label, runs in labelled.items():
            run = runs[seed]
            rows = run["trials"]
            window = [r["eval/return"] for r in rows if args.window[0] <= r["trial"] <= args.window[1]]
            table.append({
                "label": label, "seed": seed, "run_dir": run["run_dir"],
                "window_mean": float(np.mean(window)) if len(window) == args.window[1] - args.window[0] + 1 else None,
                "first_at_threshold": None if args.threshold is None else first_trial(
                    rows, lambda r: r["eval/return"] >= args.threshold),
                "first_success": first_trial(rows, lambda r: r["eval/success"] >= 1)
                if any("eval/success" in r for r in rows) else "n/a",  # n/a: the env reports no success
                "returns": [r["eval/return"] for r in rows],
                "k_step_error_percent": horizon_errors(run["run_dir"], episodes, args.horizons, args.stride),
                "plan_ms_per_step": float(np.median([r["time/plan_ms_per_step"] for r in rows if r["trial"] >= 1])),
            })
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "comparison.json").write_text(json.dumps({"window": args.window, "threshold": args.threshold,
                                                          "table": table}, indent=1))
    ks = args.horizons
    header = (f"{'model':<8} {'seed':>4} {f'mean {args.window[0]}-{args.window[1]}':>11} {'first >= thr':>12} "
              f"{'first success':>13} " + " ".join(f"{f'err% k={k}':>10}" for k in ks) + f" {'plan ms':>8}")
    print(header)
    for row in table:
        cells = [f"{row['label']:<8}", f"{row['seed']:>4}",
                 f"{'n/a' if row['window_mean'] is None else format(row['window_mean'], '.1f'):>11}",
                 f"{str(row['first_at_threshold'] if row['first_at_threshold'] is not None else 'never'):>12}",
                 f"{str(row['first_success'] if row['first_success'] is not None else 'never'):>13}"]
        cells += [f"{row['k_step_error_percent'][k]:>10.1f}" for k in ks]
        print(" ".join(cells) + f" {row['plan_ms_per_step']:>8.1f}")
    plot(table, args.out / "returns.png", args.threshold)
    for label in labelled:
        mine = [r for r in table if r["label"] == label]
        errors = {k: np.median([r["k_step_error_percent"][k] for r in mine]) for k in ks}
        means = [r["window_mean"] for r in mine if r["window_mean"] is not None]
        print(f"{label}: median over seeds of the window mean {np.median(means) if means else float('nan'):.1f}; "
              + ", ".join(f"k={k} error {errors[k]:.1f}%" for k in ks))


if __name__ == "__main__":
    main()
