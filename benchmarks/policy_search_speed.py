"""PILCO policy search, speed and memory: one evaluation of the expected long-term cost with its
gradient, at 300 GP training points and a 40-step horizon, repeated.

    python benchmarks/policy_search_speed.py --points 300 --horizon 40 --iterations 15

The system is cart-pole sized (state [x, x_dot, theta_dot, theta], theta an angle; GP input
[x, x_dot, theta_dot, sin, cos, u], 4 outputs), its GP built on random data with fixed
hyperparameters (the cost of an evaluation does not depend on what the data are), and the
policy an RBF network with 50 centres. Reports the median seconds per evaluation + gradient,
the peak resident memory during the evaluations (sampled every millisecond) and the resident
memory after each, to show it stays flat. ``--modes eager compiled`` measures both in one
run (``pilco.compile``: each step one ``torch.compile``d graph), with the compiled mode's
first call (the compile) timed apart and its cost and gradient checked against eager. Writes
the raw numbers as JSON. glibc keeps freed memory mapped, so the resident set overstates what
is live; run with
``MALLOC_MMAP_THRESHOLD_=131072`` (every large tensor mapped and unmapped) to see the live peak.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from functools import partial
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.control.pilco import long_term_cost, saturating_cost  # noqa: E402
from pets.control.policies import RBFPolicy  # noqa: E402
from pets.models.gp import ExactGP, GPParameters  # noqa: E402
from pets.models.moments import Gaussian  # noqa: E402

ANGLES = (3,)


def resident_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * 4096


def timed(call, iterations: int) -> tuple[list[float], list[int], int, int]:
    """Seconds of each of ``iterations`` calls, the resident bytes after each, before the first,
    and at their peak (sampled every millisecond by a thread)."""
    samples, running = [], [True]

    def sample() -> None:
        while running[0]:
            samples.append(resident_bytes())
            time.sleep(0.001)

    sampler = threading.Thread(target=sample, daemon=True)
    before = resident_bytes()
    sampler.start()
    seconds, after_each = [], []
    for _ in range(iterations):
        tic = time.perf_counter()
        call()
        seconds.append(time.perf_counter() - tic)
        after_each.append(resident_bytes())
    running[0] = False
    sampler.join()
    return seconds, after_each, before, max(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=300)
    parser.add_argument("--horizon", type=int, default=40)
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--centres", type=int, default=50)
    parser.add_argument("--modes", nargs="+", choices=("eager", "compiled"), default=["eager"])
    parser.add_argument("--checkpoint-steps", action="store_true", help="recompute each step in the backward pass")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "policy_search_speed.json")
    args = parser.parse_args()

    g = torch.Generator().manual_seed(0)
    n = args.points
    inputs = torch.randn(n, 6, generator=g, dtype=torch.float64)
    targets = 0.1 * torch.randn(n, 4, generator=g, dtype=torch.float64)
    params = GPParameters(torch.zeros(4, 6, dtype=torch.float64), torch.log(torch.full((4,), 0.5, dtype=torch.float64)),
                          torch.log(torch.full((4,), 0.05, dtype=torch.float64)))
    gp = ExactGP(inputs, targets, params)
    # on [x, x_dot, theta_dot, theta, sin, cos]
    policy = RBFPolicy(6, torch.tensor([10.0]), centres=args.centres, generator=g)
    start = Gaussian(torch.zeros(4, dtype=torch.float64), 0.01 * torch.eye(4, dtype=torch.float64))
    target = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], dtype=torch.float64)  # cart at 0, pole up (cos 1)
    weight = torch.diag(torch.tensor([1.0, 0, 0, 0, 1, 1], dtype=torch.float64)) / 0.25**2
    cost = saturating_cost(ANGLES, target, weight)

    def evaluate(compiled: bool) -> tuple[float, list[torch.Tensor]]:
        policy.zero_grad()
        value, _ = long_term_cost(start, policy, gp, ANGLES, cost, args.horizon, args.checkpoint_steps,
                                  compiled=compiled)
        value.backward()
        return value.item(), [p.grad.clone() for p in policy.parameters()]

    reference = evaluate(False)
    rows = []
    for mode in args.modes:
        compiled, compile_s, value_diff, grad_diff = mode == "compiled", None, 0.0, 0.0
        if compiled:  # the first call compiles; it is timed apart, and checked against eager
            tic = time.perf_counter()
            value, grads = evaluate(True)
            compile_s = time.perf_counter() - tic
            value_diff = abs(value - reference[0])
            grad_diff = max(float((a - b).abs().max()) for a, b in zip(grads, reference[1]))
        seconds, after_each, before, peak = timed(partial(evaluate, compiled), args.iterations)
        rows.append({"mode": mode, "checkpoint_steps": args.checkpoint_steps, "points": n, "horizon": args.horizon,
                     "centres": args.centres, "iterations": args.iterations, "threads": torch.get_num_threads(),
                     "seconds": seconds, "median_s": sorted(seconds)[len(seconds) // 2], "compile_s": compile_s,
                     "max_abs_cost_diff_vs_eager": value_diff, "max_abs_grad_diff_vs_eager": grad_diff,
                     "resident_before_bytes": before, "peak_resident_bytes": peak,
                     "resident_after_each_bytes": after_each})
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows[0] if len(rows) == 1 else rows, indent=1))
    mib = 2**20
    print(f"{'mode':>8} {'points':>6} {'horizon':>7} {'s per cost+grad (median)':>25} {'compile s':>9} "
          f"{'|grad - eager|':>14} {'peak RSS MiB':>12} {'RSS after 1st / last MiB':>25}")
    for row in rows:
        after_each = row["resident_after_each_bytes"]
        compile_s = "" if row["compile_s"] is None else f"{row['compile_s']:.1f}"
        print(f"{row['mode']:>8} {n:>6} {args.horizon:>7} {row['median_s']:>25.3f} {compile_s:>9} "
              f"{row['max_abs_grad_diff_vs_eager']:>14.1e} {row['peak_resident_bytes'] / mib:>12.0f} "
              f"{after_each[0] / mib:>12.0f} / {after_each[-1] / mib:.0f}")
    print(f"(resident before the first mode: {rows[0]['resident_before_bytes'] / mib:.0f} MiB; raw: {args.out})")


if __name__ == "__main__":
    main()
