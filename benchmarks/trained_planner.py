"""What would another planner have scored with the same trained models?

    python benchmarks/trained_planner.py RUN_DIR [RUN_DIR ...] --episodes 3 --threads 1 \
        --variant default --variant planner.refine.steps=10 --out OUT

Loads each run's last good checkpoint (``pets.evaluate``) and runs ``--episodes`` fresh episodes
per planner variant (space-separated ``planner.*`` overrides, or ``default``: the run's own
config) from the same env seeds ``--seed, --seed + 1, ...`` for every variant, so that the
variants are compared on the same models and the same start states (a paired comparison; the
planners' own random draws differ). Prints, per variant, the rate of success at the episode's
end and at any step (the PILCO tasks' ``eval/success_ever``, Kamthe & Deisenroth's rule), of
violations, and the mean return, over every run's episodes; and per run, the episodes
succeeding at any step. Writes ``OUT/trained_planner.json`` as it goes (every episode's
return, success and violation). Plan times are as measured, alone or not: say which.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from variants import variant_overrides  # noqa: E402

from pets.evaluate import PER_EPISODE, evaluate  # noqa: E402


def summarise(results: list[dict]) -> dict[str, float]:
    """Rates and means over every run's episodes of one variant (``evaluate``'s summaries); a rate
    the task does not have is NaN."""
    def pooled(key: str) -> list[float]:
        return [value for result in results for value in result.get(key, [])]
    summary = {"episodes": len(pooled("returns")), "return_mean": float(np.mean(pooled("returns"))),
               "plan_ms_per_step": float(np.mean([result["plan_ms_per_step"] for result in results]))}
    for _, per_episode, rate in PER_EPISODE:
        values = pooled(per_episode)
        summary[rate] = float(np.mean(values)) if values else float("nan")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", type=Path, nargs="+")
    parser.add_argument("--variant", action="append", default=[],
                        help='space-separated planner.* overrides, or "default"; repeatable')
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=10_000, help="env seed of every run's first episode")
    parser.add_argument("--threads", type=int, help="torch threads (default: the runs' own setting)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "trained_planner")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    variants = args.variant or ["default"]
    configs = [run_dir / "config.yaml" for run_dir in args.run_dirs]
    for config in configs:
        if not config.is_file():
            parser.error(f"{config.parent}: not a run directory (no config.yaml)")
    planner_keys = {variant: variant_overrides(parser, variant, configs=configs)  # on every run, before the first
                    for variant in variants}

    rows: list[dict] = []
    for variant in variants:
        overrides = planner_keys[variant] + ([] if args.threads is None else [f"threads={args.threads}"])
        results = []
        for run_dir in args.run_dirs:
            result = evaluate(run_dir, args.episodes, args.seed, overrides=overrides)
            results.append({"run_dir": str(run_dir), **result})
            ever = result.get("successes_ever")
            print(f"{variant:<40} {run_dir.name[-40:]:<40} return {result['return_mean']:7.2f}"
                  + ("" if ever is None else f"   any time {int(sum(ever))}/{len(ever)}"), flush=True)
            (args.out / "trained_planner.json").write_text(json.dumps(
                {"episodes": args.episodes, "seed": args.seed, "rows": rows + [{"variant": variant, "runs": results}]},
                indent=1))
        rows.append({"variant": variant, "runs": results, **summarise(results)})

    heading = "variant (the runs' trained models)"
    print(f"\n{heading:<40} {'episodes':>8} {'return':>8} {'success':>8} {'any time':>8} "
          f"{'violation':>9} {'ms/step':>8}")
    for row in rows:
        print(f"{row['variant']:<40} {row['episodes']:>8} {row['return_mean']:>8.2f} {row['success_rate']:>8.2f} "
              f"{row['success_ever_rate']:>8.2f} {row['violation_rate']:>9.2f} {row['plan_ms_per_step']:>8.1f}")
    (args.out / "trained_planner.json").write_text(json.dumps(
        {"episodes": args.episodes, "seed": args.seed, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
