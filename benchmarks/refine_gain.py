"""Does gradient refinement (planner.refine) improve a trained model's plans, and at which step size?

    python benchmarks/refine_gain.py RUN_DIR --lr 0.001 0.003 0.01 0.03 --steps 20 --threads 1 --out OUT

From states of the run's own last trial or so (every 4th of its buffer's last 120 observations),
plans once per state with the run's planner and ``planner.refine`` at each step size (from a
fresh warm start, the agent's generator seeded 0, so every step size sees the same states and
the same sampling), and records what the agent itself measures: the predicted return of the
solution's refinement less the solution's, on fresh draws common to both and independent of
the draws the refinement ascended on (``planner/refine_return_gain``, per state). A positive
gain is a better plan under the model, not an overfit to the refinement's own draws. Prints the
mean, the median and the share of states with a positive gain per step size; writes
``OUT/refine_gain.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.build import build  # noqa: E402
from pets.checkpoint import load_latest_checkpoint  # noqa: E402
from pets.config import RefineConfig, load_config  # noqa: E402
from pets.control.mpc import MPCAgent  # noqa: E402
from pets.tasks import get_task  # noqa: E402
from pets.video import close_env  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--lr", type=float, nargs="+", default=[0.001, 0.003, 0.01, 0.03])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "refine_gain")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    cfg = load_config(args.run_dir / "config.yaml", ["progress=false", f"threads={args.threads}"])
    if cfg.controller != "mpc":
        parser.error(f"{args.run_dir}: controller {cfg.controller!r} does not plan with the MPC planner")
    task = get_task(cfg.task)
    state, checkpoint = load_latest_checkpoint(args.run_dir)
    parts = build(cfg, task)
    try:
        parts.model.load_state_dict(state["model"])
        with np.load(args.run_dir / "buffer.npz", allow_pickle=False) as buffer:
            states = buffer["obs"][-120::4]
        space = parts.env.action_space
        rows = []
        for lr in args.lr:
            planner = dataclasses.replace(cfg.planner, refine=RefineConfig(steps=args.steps, lr=lr))
            agent = MPCAgent(parts.model, task, planner, space.low, space.high, torch.Generator().manual_seed(0))
            gains = []
            for obs in states:
                agent.reset()
                with torch.no_grad():
                    agent.plan(obs)
                if agent.refined["gain_steps"]:  # the solution and its refinement both feasible
                    gains.append(agent.refined["gain"])
            gains_array = np.array(gains)
            rows.append({"lr": lr, "steps": args.steps, "states": len(states), "gains": gains,
                         "mean": float(gains_array.mean()), "median": float(np.median(gains_array)),
                         "positive": float((gains_array > 0).mean())})
            print(f"lr {lr:<8g} steps {args.steps}: gain mean {rows[-1]['mean']:7.3f} median "
                  f"{rows[-1]['median']:7.3f} positive {rows[-1]['positive']:.2f} ({len(gains)} of {len(states)} "
                  "states feasible)", flush=True)
            (args.out / "refine_gain.json").write_text(json.dumps(
                {"run_dir": str(args.run_dir), "checkpoint": checkpoint.name, "rows": rows}, indent=1))
    finally:
        close_env(parts.env)
        parts.threads.close()

    print(f"\n{'lr':>8} {'steps':>6} {'mean gain':>10} {'median':>8} {'positive':>9} {'states':>7}")
    for row in rows:
        print(f"{row['lr']:>8g} {row['steps']:>6} {row['mean']:>10.3f} {row['median']:>8.3f} {row['positive']:>9.2f} "
              f"{len(row['gains']):>7}")


if __name__ == "__main__":
    main()
