"""PILCO policy search, speed and memory: one evaluation of the expected long-term cost with its
gradient, at 300 GP training points and a 40-step horizon, repeated.

    python benchmarks/policy_search_speed.py --points 300 --horizon 40 --iterations 15

The system is cart-pole sized (state [x, x_dot, theta_dot, theta], theta an angle; GP input
[x, x_dot, theta_dot, sin, cos, u], 4 outputs), its GP built on random data with fixed
hyperparameters (the cost of an evaluation does not depend on what the data are), and the
policy an RBF network with 50 centres. Reports the median seconds per evaluation + gradient,
the peak resident memory during the evaluations (sampled every millisecond) and the resident
memory after each, to show it stays flat. Writes the raw numbers as JSON. glibc keeps freed
memory mapped, so the resident set overstates what is live; run with
``MALLOC_MMAP_THRESHOLD_=131072`` (every large tensor mapped and unmapped) to see the live peak.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, default=300)
    parser.add_argument("--horizon", type=int, default=40)
    parser.add_argument("--iterations", type=int, default=15)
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
    policy = RBFPolicy(6, torch.tensor([10.0]), centres=50, generator=g)  # on [x, x_dot, theta_dot, theta, sin, cos]
    start = Gaussian(torch.zeros(4, dtype=torch.float64), 0.01 * torch.eye(4, dtype=torch.float64))
    target = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.0, 1.0], dtype=torch.float64)  # cart at 0, pole up (cos 1)
    weight = torch.diag(torch.tensor([1.0, 0, 0, 0, 1, 1], dtype=torch.float64)) / 0.25**2
    cost = saturating_cost(ANGLES, target, weight)

    samples, running = [], True

    def sample() -> None:
        while running:
            samples.append(resident_bytes())
            time.sleep(0.001)

    sampler = threading.Thread(target=sample, daemon=True)
    before = resident_bytes()
    sampler.start()
    seconds, after_each = [], []
    for _ in range(args.iterations):
        policy.zero_grad()
        tic = time.perf_counter()
        value, _ = long_term_cost(start, policy, gp, ANGLES, cost, args.horizon, args.checkpoint_steps)
        value.backward()
        seconds.append(time.perf_counter() - tic)
        after_each.append(resident_bytes())
    running = False
    sampler.join()
    seconds_sorted = sorted(seconds)
    result = {"checkpoint_steps": args.checkpoint_steps, "points": n, "horizon": args.horizon,
              "iterations": args.iterations, "threads": torch.get_num_threads(),
              "seconds": seconds, "median_s": seconds_sorted[len(seconds) // 2],
              "resident_before_bytes": before, "peak_resident_bytes": max(samples),
              "resident_after_each_bytes": after_each}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    mib = 2**20
    print(f"{'points':>6} {'horizon':>7} {'s per cost+grad (median)':>25} {'peak RSS MiB':>12} "
          f"{'RSS after 1st / last MiB':>25}")
    print(f"{n:>6} {args.horizon:>7} {result['median_s']:>25.3f} {max(samples) / mib:>12.0f} "
          f"{after_each[0] / mib:>12.0f} / {after_each[-1] / mib:.0f}")
    print(f"(resident before: {before / mib:.0f} MiB; raw numbers: {args.out})")


if __name__ == "__main__":
    main()
