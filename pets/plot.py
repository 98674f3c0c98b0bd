"""Learning curves: ``python -m pets.plot RUN_DIR... [--out curves.png]``.

Each argument is a run directory or a folder holding run directories (a sweep's output).
Runs are grouped by task and config name plus any override that differs between them
(``configs/cartpole.yaml seed=0..4`` is one group of five seeds); each group is drawn as the
mean return against env steps with its spread over seeds (min to max) shaded.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import yaml

IGNORED_IN_GROUPING = {"seed", "run_dir", "name", "progress", "tensorboard", "video_every", "video_frames",
                       "device"}


def find_runs(paths: list[Path]) -> list[Path]:
    runs = []
    for path in paths:
        if (path / "trials.jsonl").is_file():
            runs.append(path)
        elif path.is_dir():
            runs.extend(sorted(p.parent for p in path.rglob("trials.jsonl")))
        else:
            raise FileNotFoundError(f"{path}: neither a run directory nor a folder of runs")
    return runs


def load_run(run_dir: Path) -> tuple[dict, list[dict]]:
    config = yaml.safe_load((run_dir / "config.yaml").read_text()) if (run_dir / "config.yaml").is_file() else {}
    rows = [json.loads(line) for line in (run_dir / "trials.jsonl").read_text().splitlines() if line.strip()]
    return config, rows


def _flat(config: dict, prefix: str = "") -> dict[str, object]:
    flat = {}
    for key, value in config.items():
        if isinstance(value, dict):
            flat |= _flat(value, f"{prefix}{key}.")
        else:
            flat[prefix + key] = value
    return flat


def group_runs(runs: list[Path]) -> dict[str, list[list[dict]]]:
    """``label -> [rows of each seed]``; the label names the task, config and differing keys."""
    loaded = [(run, _flat(config), rows) for run, (config, rows) in ((r, load_run(r)) for r in runs)]
    keys = set().union(*(flat.keys() for _, flat, _ in loaded)) - IGNORED_IN_GROUPING
    differing = sorted(k for k in keys if len({repr(flat.get(k)) for _, flat, _ in loaded}) > 1)
    groups: dict[str, list[list[dict]]] = {}
    for run, flat, rows in loaded:
        label = f"{flat.get('task', '?')} / {flat.get('name', run.name)}"
        extra = [f"{k}={flat.get(k)}" for k in differing if k not in ("task", "name")]
        groups.setdefault(" ".join([label, *extra]), []).append(rows)
    return groups


def curve(seeds: list[list[dict]], metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Env steps, mean, min, max over seeds, up to the trial every seed reached."""
    length = min(len(rows) for rows in seeds)
    steps = np.mean([[row["time/env_steps"] for row in rows[:length]] for rows in seeds], axis=0)
    values = np.array([[row[metric] for row in rows[:length]] for rows in seeds])
    return steps, values.mean(0), values.min(0), values.max(0)


def plot(groups: dict[str, list[list[dict]]], out: Path, metric: str = "eval/return", title: str | None = None
         ) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, seeds in groups.items():
        steps, mean, low, high = curve(seeds, metric)
        (line,) = ax.plot(steps, mean, label=f"{label} ({len(seeds)} seed{'s' * (len(seeds) > 1)})")
        if len(seeds) > 1:
            ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel(metric + " (mean; shaded: min to max over seeds)")
    ax.set_title(title or "learning curves", fontsize=9)
    ax.grid(alpha=0.3)
    # Below the axes: labels that name several overrides are too long to sit on the curves.
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0, -0.13), frameon=False)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def prediction_figure(prediction, observed: np.ndarray, real_cost: np.ndarray):
    """PILCO's figure of a trial: per state entry, the predicted mean +- 2 std over the horizon
    (``prediction``: ``pets.control.pilco.Prediction``) against the observed states ``[T + 1, D]``,
    and the predicted expected cost against the real cost ``[T]`` per step. A matplotlib figure,
    or None where matplotlib (the ``plot`` extra) is missing."""
    if importlib.util.find_spec("matplotlib") is None:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    D = observed.shape[1]
    fig, axes = plt.subplots(1, D + 1, figsize=(2.6 * (D + 1), 2.6))
    steps = np.arange(len(prediction.mean))
    for d, ax in enumerate(axes[:D]):
        mean, std = prediction.mean[:, d], prediction.std[:, d]
        ax.fill_between(steps, mean - 2 * std, mean + 2 * std, alpha=0.25, linewidth=0)
        ax.plot(steps, mean, label="predicted (+- 2 std)")
        ax.plot(np.arange(len(observed)), observed[:, d], "k.", markersize=3, label="observed")
        ax.set_title(f"state {d}", fontsize=8)
    axes[D].plot(steps[1:], prediction.cost, label="predicted E[cost]")
    axes[D].plot(np.arange(1, len(real_cost) + 1), real_cost, "k.", markersize=3, label="real cost")
    axes[D].set_title("cost", fontsize=8)
    for ax in axes:
        ax.tick_params(labelsize=7)
        ax.set_xlabel("step", fontsize=7)
    axes[0].legend(fontsize=6)
    axes[D].legend(fontsize=6)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pets.plot", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("curves.png"))
    parser.add_argument("--metric", default="eval/return")
    parser.add_argument("--title")
    args = parser.parse_args(argv)
    try:
        runs = find_runs(args.runs)
    except FileNotFoundError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if not runs:
        print("error: no runs (no trials.jsonl) under " + " ".join(map(str, args.runs)), file=sys.stderr)
        return 2
    groups = group_runs(runs)
    if importlib.util.find_spec("matplotlib") is None:
        print("error: pets.plot draws with matplotlib, which is not installed: pip install -e '.[plot]'",
              file=sys.stderr)
        return 2
    plot(groups, args.out, args.metric, args.title)
    for label, seeds in groups.items():
        _, mean, low, high = curve(seeds, args.metric)
        print(f"{label}: {len(seeds)} runs, final {args.metric} {mean[-1]:.2f} (min {low[-1]:.2f}, max {high[-1]:.2f})")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
