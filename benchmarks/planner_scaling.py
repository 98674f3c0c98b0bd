"""Does a larger planner, or a differently trained model, get more out of the same data?

    python benchmarks/planner_scaling.py --run RUN_DIR --steps 200 --episodes 2 \
        --variant default --variant "planner.horizon=30" --variant "model.max_epochs=100"

Fits the run's model afresh (its config, its seed) on the run's ``buffer.npz`` (all the data
it collected), then, for each variant, runs the same episodes (env seeds 20000, 20001, ...;
``--steps`` steps each; data not kept) and reports the mean return per step and the planning
milliseconds per step. Only ``planner.*`` and ``model.*`` keys may vary; a variant with model
keys fits its own model (same seed, same data, from scratch), the others share the default
fit. Writes ``OUT/planner_scaling.json`` as it goes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from variants import variant_overrides  # noqa: E402

import pets  # noqa: E402,F401
from pets.buffer import ReplayBuffer  # noqa: E402
from pets.build import Parts, build  # noqa: E402
from pets.config import Config, load_config  # noqa: E402
from pets.control.mpc import MPCAgent  # noqa: E402
from pets.rollout import run_episode, scratch_buffer  # noqa: E402
from pets.tasks import Task, get_task  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True, help="a run directory (config.yaml, buffer.npz)")
    parser.add_argument("--variant", action="append", default=[],
                        help='space-separated planner.* or model.* overrides, or "default"; repeatable')
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "planner_scaling")
    args = parser.parse_args()
    for needed in ("config.yaml", "buffer.npz"):
        if not (args.run / needed).is_file():
            parser.error(f"--run {args.run}: no {needed} there (a train.py run directory has both)")
    variants = {variant: variant_overrides(parser, variant, ("planner", "model"), configs=[args.run / "config.yaml"])
                for variant in args.variant or ["default"]}  # all checked before the fit
    args.out.mkdir(parents=True, exist_ok=True)

    data = ReplayBuffer.load(args.run / "buffer.npz")
    fits = {}

    def fitted(model_overrides: tuple[str, ...]) -> tuple[Config, Task, Parts, dict]:
        """A run's parts, its model fitted from scratch on all the run's data."""
        if model_overrides not in fits:
            cfg = load_config(args.run / "config.yaml", ["video_every=0", "progress=false", *model_overrides])
            task = get_task(cfg.task)
            parts = build(cfg, task)
            start = time.perf_counter()
            epochs = parts.model.fit(data.transitions(), np.random.default_rng([cfg.seed, 1]))
            fit = {"fit_s": time.perf_counter() - start, "epochs": len(epochs),
                   "elite_holdout_mse": epochs[-1]["model/elite/holdout_mse"]}
            print(f"model {' '.join(model_overrides) or 'default'}: fitted on {len(data)} transitions in "
                  f"{fit['fit_s']:.0f} s ({fit['epochs']} epochs, elite holdout MSE "
                  f"{fit['elite_holdout_mse']:.4f})", flush=True)
            fits[model_overrides] = cfg, task, parts, fit
        return fits[model_overrides]

    rows = []
    for variant, overrides in variants.items():
        cfg, task, parts, fit = fitted(tuple(item for item in overrides if item.startswith("model.")))
        space = parts.env.action_space
        planner_cfg = load_config(args.run / "config.yaml", overrides).planner
        agent = MPCAgent(parts.model, task, planner_cfg, space.low, space.high,
                         torch.Generator(parts.device).manual_seed(cfg.seed))
        results = [run_episode(parts.env, agent, scratch_buffer(parts.env, args.steps), args.steps,
                               seed=20_000 + episode) for episode in range(args.episodes)]
        per_step = [r["eval/return"] / r["eval/steps"] for r in results]
        rows.append({"variant": variant, "return_per_step": float(np.mean(per_step)),
                     "return_per_step_episodes": per_step,
                     "plan_ms_per_step": float(np.mean([r["time/plan_ms_per_step"] for r in results])),
                     **fit})
        print(f"{variant:<60} return/step {rows[-1]['return_per_step']:7.3f}   "
              f"plan {rows[-1]['plan_ms_per_step']:7.1f} ms/step", flush=True)
        (args.out / "planner_scaling.json").write_text(json.dumps(
            {"run": str(args.run), "steps": args.steps, "episodes": args.episodes,
             "transitions": len(data), "rows": rows}, indent=1))

    print(f"\n{'variant':<60} {'return/step':>11} {'ms/step':>8}")
    for row in rows:
        print(f"{row['variant']:<60} {row['return_per_step']:>11.3f} {row['plan_ms_per_step']:>8.1f}")


if __name__ == "__main__":
    main()
