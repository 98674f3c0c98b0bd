"""Model changes measured on the same data: fit each variant afresh, score its k-step error.

    python benchmarks/model_fit_horizon.py --run RUN_DIR --fit-trials 20 --eval-trials 3 \
        --variant baseline= --variant long="model.max_epochs=100 model.patience=20" \
        --out benchmarks/out/model_fit_horizon

Takes a run's stored transitions (``RUN_DIR/buffer.npz``, trials of fixed length): the first
``--fit-trials`` trials are the training data, the next ``--eval-trials`` trials the held-out
episodes. Each ``--variant NAME="key=value ..."`` is the run's config with those overrides; its
model is built fresh (``pets.models.MODELS``), fitted once per ``--seeds`` entry as the
trainer fits it (``model.fit``), and scored as ``benchmarks/model_horizon_error.py`` scores a
run: from every ``--stride``-th state of the held-out episodes the elite members replay the
episode's actions open loop (mean predictions), and the predicted k-step return is compared
with the true one. The error is the members' average's mean absolute error relative to the
mean absolute true k-step return (the figure issue 15 quotes). Prints a table; writes
``OUT/model_fit_horizon.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from model_horizon_error import open_loop_returns  # noqa: E402

from pets.buffer import ReplayBuffer, Transitions  # noqa: E402
from pets.config import load_config  # noqa: E402
from pets.models import MODELS  # noqa: E402
from pets.tasks import get_task  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--fit-trials", type=int, default=20)
    parser.add_argument("--eval-trials", type=int, default=3)
    parser.add_argument("--variant", action="append", required=True, help='NAME="key=value ..." (may be empty)')
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 10, 20, 30])
    parser.add_argument("--stride", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "model_fit_horizon")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    base = load_config(args.run / "config.yaml", ["video_every=0", "progress=false"])
    task = get_task(base.task)
    if task.reward_fn is None or task.termination_fn is not None:
        parser.error(f"task {base.task!r}: this check needs a reward function and no termination")
    env = task.make_env()
    dt = getattr(env.unwrapped, "dt", None)
    length = base.trial_length or env.spec.max_episode_steps
    data = ReplayBuffer.load(args.run / "buffer.npz").transitions()
    fit_end, eval_end = args.fit_trials * length, (args.fit_trials + args.eval_trials) * length
    if len(data.obs) < eval_end:
        parser.error(f"{args.run} holds {len(data.obs) // length} trials, fewer than --fit-trials + --eval-trials")
    train = Transitions(*(None if v is None else v[:fit_end] for v in data))

    longest = max(args.horizons)
    obs = torch.as_tensor(data.obs, dtype=torch.float32)
    action = torch.as_tensor(data.action, dtype=torch.float32)
    rewards = task.reward_fn(obs, action, torch.as_tensor(data.next_obs, dtype=torch.float32))
    starts = torch.cat([torch.arange(t * length, (t + 1) * length - longest + 1, args.stride)
                        for t in range(args.fit_trials, args.fit_trials + args.eval_trials)])
    windows = starts[:, None] + torch.arange(longest)
    truth_all = rewards[windows].cumsum(-1)

    rows = []
    for item in args.variant:
        name, _, overrides = item.partition("=")
        cfg = load_config(args.run / "config.yaml", ["video_every=0", "progress=false", *shlex.split(overrides)])
        for seed in args.seeds:
            torch.manual_seed(seed)
            model = MODELS[cfg.model.type](obs.shape[1], action.shape[1], cfg.model, task, seed, dt)
            started = time.perf_counter()
            history = model.fit(train, np.random.default_rng([seed, 1]))
            fit_s = time.perf_counter() - started
            predicted = open_loop_returns(model.planning_view(torch.float32), task, obs[starts], action[windows],
                                          longest)
            errors, correlations = {}, {}
            for k in args.horizons:
                truth, guess = truth_all[:, k - 1], predicted[..., k - 1].mean(0)
                errors[k] = 100 * (guess - truth).abs().mean().item() / max(truth.abs().mean().item(), 1e-9)
                correlations[k] = float(np.corrcoef(guess.numpy(), truth.numpy())[0, 1])
            rows.append({"variant": name, "overrides": overrides, "seed": seed, "fit_s": fit_s,
                         "epochs": len(history), "holdout_mse": history[-1]["model/holdout_mse_best"],
                         "error_percent": errors, "correlation": correlations})
            print(f"{name:<16} seed {seed}: {len(history)} epochs in {fit_s:.0f} s, holdout mse "
                  f"{rows[-1]['holdout_mse']:.4f}, " + ", ".join(f"k={k} {errors[k]:.1f}%" for k in args.horizons),
                  flush=True)
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "model_fit_horizon.json").write_text(json.dumps(
                {"run": str(args.run), "fit_trials": args.fit_trials, "eval_trials": args.eval_trials,
                 "starts": len(starts), "rows": rows}, indent=1))

    print(f"\n{len(starts)} open-loop starts in trials {args.fit_trials}-{args.fit_trials + args.eval_trials - 1}; "
          f"fitted on trials 0-{args.fit_trials - 1} ({fit_end} transitions)")
    print(f"{'variant':<16} {'fits':>4} {'epochs':>6} {'fit s':>6} {'holdout mse':>11} "
          + " ".join(f"{f'err% k={k}':>10}" for k in args.horizons) + " " + f"{'corr k=20':>9}")
    for name in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == name]
        mean = {k: np.mean([r["error_percent"][k] for r in mine]) for k in args.horizons}
        corr = np.mean([r["correlation"].get(20, np.nan) for r in mine])
        print(f"{name:<16} {len(mine):>4} {np.mean([r['epochs'] for r in mine]):>6.1f} "
              f"{np.mean([r['fit_s'] for r in mine]):>6.0f} {np.mean([r['holdout_mse'] for r in mine]):>11.4f} "
              + " ".join(f"{mean[k]:>10.1f}" for k in args.horizons) + f" {corr:>9.3f}")


if __name__ == "__main__":
    main()
