"""A long run's return per trial against environment steps, with published figures marked.

    python benchmarks/long_run_curve.py --run RUN_DIR --out docs/img/halfcheetah_long.png \
        --data docs/data/halfcheetah_long_seed0.jsonl

Reads ``RUN_DIR/trials.jsonl`` (one row per trial, resumes included) and plots ``eval/return``
against the cumulative ``time/env_steps``. For half-cheetah runs it marks the MBBL benchmark's
figures (Wang et al. 2019, "Benchmarking model-based reinforcement learning", HalfCheetah,
mean return after 200k steps; PETS-CEM also at 1M) and issue 15's bar (2800 at 100k steps).
Prints the per-trial table's tail and a summary; ``--data`` copies the rows it plotted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

MBBL_HALFCHEETAH = {  # method: (env steps, mean return, std or None); Wang et al. 2019, as issue 15 quotes them
    "PETS-CEM": (200_000, 2795.0, 880.0),
    "ME-TRPO": (200_000, 2284.0, None),
    "MB-MPO": (200_000, 3639.0, None),
    "SAC": (200_000, 4001.0, None),
    "TD3": (200_000, 3614.0, None),
    "PETS-CEM, 1M steps": (1_000_000, 2876.0, None),
}
BAR = (100_000, 2800.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True, help="the plot (PNG)")
    parser.add_argument("--data", type=Path, default=None, help="write the plotted rows here (JSON lines)")
    parser.add_argument("--title", default=None)
    args = parser.parse_args()
    rows = [json.loads(line) for line in (args.run / "trials.jsonl").read_text().splitlines() if line.strip()]
    if not rows:
        sys.exit(f"{args.run}/trials.jsonl has no trials yet")
    steps = np.array([row["time/env_steps"] for row in rows])  # cumulative over the run
    returns = np.array([row["eval/return"] for row in rows])
    last = rows[-1]["trial"]
    print(f"{args.run.name}: trials 0-{last}, {int(steps[-1])} env steps")
    for lo in range(0, len(rows), 10):
        chunk = returns[lo:lo + 10]
        print(f"  trials {lo:>3}-{lo + len(chunk) - 1:>3}: mean {chunk.mean():8.1f}, max {chunk.max():8.1f}")
    if args.data is not None:
        args.data.parent.mkdir(parents=True, exist_ok=True)
        args.data.write_text("".join(json.dumps(row) + "\n" for row in rows))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install -e '.[plot]'): no plot written")
        return
    is_cheetah = "halfcheetah" in args.run.name
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(steps / 1000, returns, marker="o", markersize=3, label=f"this toolkit, {args.run.name.split('__')[2]}")
    if is_cheetah:
        for name, (at, value, std) in MBBL_HALFCHEETAH.items():
            if at > 250_000:
                ax.axhline(value, color="grey", linestyle=":", linewidth=1)
                ax.annotate(f"{name}: {value:.0f}", (0, value), textcoords="offset points", xytext=(2, 3), fontsize=7)
                continue
            ax.errorbar([at / 1000], [value], yerr=None if std is None else [[std], [std]],
                        fmt="s", markersize=5, capsize=3, label=f"MBBL {name} at {at // 1000}k: {value:.0f}")
        ax.plot([BAR[0] / 1000], [BAR[1]], marker="*", markersize=12, color="red", linestyle="none",
                label=f"issue 15 bar: {BAR[1]:.0f} at {BAR[0] // 1000}k")
        ax.set_xlim(0, 210)
    ax.set_xlabel("environment steps (thousands)")
    ax.set_ylabel("return per 1000-step trial")
    ax.set_title(args.title or f"{args.run.name}: trials 0-{last}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
