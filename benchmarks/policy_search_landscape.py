"""Why does PILCO's policy search stop where it stops? The predicted long-term cost around a
checkpoint's policy, probed along a random unit direction in its parameters.

    python benchmarks/policy_search_landscape.py --run RUN_DIR --trial 10 --horizons 10 25 40

For each horizon: the cost ``f0`` at the stored policy, the directional derivative autograd
gives, and central differences ``(f(+e) - f(-e)) / 2e`` with the curvature ``(f(+e) + f(-e) -
2 f0) / e^2`` at step lengths ``e`` from 1e-8 to 1e-2. Where the differences agree with autograd
over a range of ``e`` the cost is smooth there; where they scatter at small ``e`` the cost's
rounding noise is about ``e * |scatter|``; a large curvature says how short a step must be
for the gradient to predict it. Then policy searches from the stored policy at the config's
horizon, each keeping the best point it evaluated: ``optimize_policy`` as the agent runs it
(torch's L-BFGS, strong-Wolfe line search, its default tolerances) for ``--budget``
iterations (at most three times that many evaluations), and Adam at fixed learning rates
(``--adam``) for ``--budget`` evaluations. The agent's own objective (its config's
noise settings), eagerly. ``--inducing-jitter`` replaces the FITC jitter on ``K_mm``
(``pets.models.sparse_gp.INDUCING_JITTER``; 0 gives the posterior as it was before it) for a
checkpoint whose GP is sparse, to compare the two on the same hyperparameters and inducing
inputs. Prints two tables; writes the raw numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(ROOT / "benchmarks"))

from policy_search_restarts import restore_problem  # noqa: E402

from pets.checkpoint import CheckpointError  # noqa: E402
from pets.control.pilco import optimize_policy  # noqa: E402
from pets.models import sparse_gp  # noqa: E402

STEPS = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--trial", type=int, required=True, help="the checkpoint of this trial")
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 25, 40])
    parser.add_argument("--budget", type=int, default=100, help="evaluations per search (L-BFGS: its iterations)")
    parser.add_argument("--adam", type=float, nargs="*", default=[1e-2, 1e-3], help="Adam learning rates")
    parser.add_argument("--seed", type=int, default=0, help="the random direction")
    parser.add_argument("--inducing-jitter", type=float, default=None,
                        help="the FITC jitter on K_mm, times the signal variance (default: the package's)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "policy_search_landscape.json")
    args = parser.parse_args()

    if args.inducing_jitter is not None:
        sparse_gp.INDUCING_JITTER = args.inducing_jitter
    try:
        parts, _, _, start = restore_problem(args.run, args.trial, ("pilco.compile=false",))
    except CheckpointError as error:
        parser.error(str(error))
    agent, horizon = parts.agent, parts.agent.horizon
    policy = agent.policy
    parameters = list(policy.parameters())
    stored = [p.detach().clone() for p in parameters]
    count = sum(p.numel() for p in parameters)
    direction = torch.randn(count, generator=torch.Generator().manual_seed(args.seed), dtype=torch.float64)
    direction /= direction.norm()

    def restore(offset: float = 0.0) -> None:
        with torch.no_grad():
            at = 0
            for p, kept in zip(parameters, stored):
                p.copy_(kept + offset * direction[at: at + p.numel()].reshape(p.shape))
                at += p.numel()

    probes = []
    for h in args.horizons:
        agent.horizon = h
        objective = agent.objective(start, policy)
        restore()
        policy.zero_grad()
        value = objective()
        value.backward()
        gradient = torch.cat([p.grad.reshape(-1) for p in parameters])
        f0, slope = float(value.detach()), float(gradient @ direction)
        rows = []
        for e in STEPS:
            with torch.no_grad():
                restore(e)
                plus = float(objective())
                restore(-e)
                minus = float(objective())
            rows.append({"step": e, "central": (plus - minus) / (2 * e), "curvature": (plus + minus - 2 * f0) / e**2})
        restore()
        probes.append({"horizon": h, "cost": f0, "autograd": slope, "gradient_norm": float(gradient.norm()),
                       "rows": rows})
    agent.horizon = horizon
    objective = agent.objective(start, policy)
    restore()
    with torch.no_grad():
        start_cost = float(objective())

    searches = []
    restore()
    began = time.perf_counter()
    result = optimize_policy(policy, objective, args.budget)
    searches.append({"search": "optimize_policy (L-BFGS, strong Wolfe)", "best": result.value,
                     "evaluations": result.evaluations, "iterations": result.iterations, "stop": result.stop,
                     "gradient": result.gradient, "seconds": time.perf_counter() - began})
    for rate in args.adam:
        restore()
        optimizer = torch.optim.Adam(parameters, lr=rate)
        best, began = math.inf, time.perf_counter()
        for _ in range(args.budget):
            optimizer.zero_grad()
            value = objective()
            value.backward()
            best = min(best, float(value.detach()))
            optimizer.step()
        searches.append({"search": f"Adam, learning rate {rate:g}", "best": best, "evaluations": args.budget,
                         "iterations": args.budget, "stop": "budget", "gradient": math.nan,
                         "seconds": time.perf_counter() - began})
    restore()

    print(f"{args.run} (trial {args.trial}): {count} policy parameters, a random unit direction (seed {args.seed}); "
          f"{type(agent.model.gp).__name__}, largest |inverse| entry {float(agent.model.gp.inverse.abs().max()):.3g}, "
          f"FITC jitter {sparse_gp.INDUCING_JITTER:g}")
    print(f"{'horizon':>7} {'cost':>10} {'autograd':>11} " + " ".join(f"{'e=' + format(e, 'g'):>11}" for e in STEPS))
    for probe in probes:
        print(f"{probe['horizon']:>7} {probe['cost']:>10.4f} {probe['autograd']:>+11.4f} "
              + " ".join(f"{row['central']:>+11.4f}" for row in probe["rows"]))
        print(f"{'':>7} {'':>10} {'curvature':>11} " + " ".join(f"{row['curvature']:>+11.2e}" for row in probe["rows"]))
    print(f"\nsearches from the stored policy at the config's horizon, {horizon} (its cost there: {start_cost:.4f}):")
    print(f"{'search':<40} {'best cost':>10} {'evaluations':>11} {'iterations':>10} {'stop':>11} "
          f"{'max |grad|':>10} {'s':>6}")
    for s in searches:
        print(f"{s['search']:<40} {s['best']:>10.4f} {s['evaluations']:>11} {s['iterations']:>10} {s['stop']:>11} "
              f"{s['gradient']:>10.3g} {s['seconds']:>6.0f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"run": str(args.run), "trial": args.trial, "parameters": count,
                                    "gp": type(agent.model.gp).__name__, "inducing_jitter": sparse_gp.INDUCING_JITTER,
                                    "inverse_max": float(agent.model.gp.inverse.abs().max()),
                                    "start_cost": start_cost, "horizon": horizon, "probes": probes,
                                    "searches": searches}, indent=1) + "\n")
    print(f"raw numbers: {args.out}")


if __name__ == "__main__":
    main()
