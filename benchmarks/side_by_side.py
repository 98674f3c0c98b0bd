"""Two runs at once against one alone: does a second ``train.py`` collapse the first?

    python benchmarks/side_by_side.py --out benchmarks/out/side_by_side
    python benchmarks/side_by_side.py --variant threads=2 --variant OMP_WAIT_POLICY=ACTIVE

For each variant (``key=value``: a config override, or an upper-case environment variable for
the runs), the default config runs alone, then twice at once (seeds 0 and 1, started
together), in the same invocation. Speed is the median over MPC trials of the mean planning
time per control step (``time/plan_ms_per_step``) and the wall time per env step of the whole
run. Prints a table; writes ``results.json``. Nothing else should run on the machine meanwhile.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def start(config: str, seed: int, runs: Path, variant: list[str], extra: list[str]) -> subprocess.Popen:
    env = dict(os.environ)
    overrides = []
    for item in variant:
        key, value = item.split("=", 1)
        if key.isupper():
            env[key] = value
        else:
            overrides.append(item)
    command = [sys.executable, str(ROOT / "train.py"), "--config", config, f"seed={seed}", f"run_dir={runs}",
               "video_every=0", "progress=false", "tensorboard=false", *extra, *overrides]
    return subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def speeds(run_dir: Path) -> dict[str, float]:
    rows = [json.loads(line) for line in (run_dir / "trials.jsonl").read_text().splitlines()]
    mpc = [row for row in rows if row["trial"] >= 1]
    return {"plan_ms_per_step": float(np.median([row["time/plan_ms_per_step"] for row in mpc])),
            "wall_ms_per_step": 1e3 * rows[-1]["time/wall_s"] / rows[-1]["time/env_steps"]}


def measure(config: str, runs: Path, variant: list[str], extra: list[str], together: int) -> list[dict[str, float]]:
    runs.mkdir(parents=True, exist_ok=True)
    processes = [start(config, seed, runs, variant, extra) for seed in range(together)]
    for process in processes:
        _, err = process.communicate()
        if process.returncode != 0:
            raise SystemExit(f"a run failed ({process.returncode}): {err.strip().splitlines()[-1:]}")
    return [speeds(run_dir) for run_dir in sorted(runs.iterdir())]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=str(ROOT / "configs" / "cartpole.yaml"))
    parser.add_argument("--variant", action="append", nargs="*", default=None,
                        help="key=value settings of one variant (repeat the flag for more variants)")
    parser.add_argument("--trials", type=int, default=3, help="MPC trials per run")
    parser.add_argument("--trial-length", type=int, help="env steps per trial (default: the env's)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "side_by_side")
    args = parser.parse_args()
    variants = args.variant or [[]]
    extra = [f"trials={args.trials}"] + ([f"trial_length={args.trial_length}"] if args.trial_length else [])
    stamp = time.strftime("%Y%m%d-%H%M%S")
    results = []
    for variant in variants:
        name = " ".join(variant) or "default"
        base = args.out / stamp / (name.replace(" ", "_").replace("=", "-") or "default")
        alone = measure(args.config, base / "alone", variant, extra, together=1)[0]
        pair = measure(args.config, base / "together", variant, extra, together=2)
        results.append({"variant": name, "alone": alone, "together": pair})
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.json").write_text(json.dumps({"config": args.config, "trials": args.trials,
                                                           "cpus": os.cpu_count(), "results": results}, indent=2))
    print(f"{'variant':<34} {'alone ms/step':>14} {'together ms/step':>18} {'kept speed':>11}")
    for row in results:
        alone = row["alone"]["plan_ms_per_step"]
        together = [r["plan_ms_per_step"] for r in row["together"]]
        kept = alone / max(together)
        print(f"{row['variant']:<34} {alone:>14.1f} {' / '.join(f'{t:.1f}' for t in together):>18} {kept:>10.0%}")
    print(f"raw numbers: {args.out / 'results.json'}")


if __name__ == "__main__":
    main()
