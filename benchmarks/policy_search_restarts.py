"""Is a stuck PILCO run stuck in policy search? Re-run the search on the problem a checkpoint
holds (its GP, its start distribution, its cost) from the stored policy and from fresh ones.

    python benchmarks/policy_search_restarts.py --run RUN_DIR [--trial K] --fresh 6 --iterations 100

For the run's latest checkpoint (or trial ``K``'s): the predicted long-term cost of the stored policy (the one
its last trial ran), the gradient's norm there, and where its pre-squash outputs sit (how many
centres' outputs lie in the flat tops of the saturation, ``|u| mod pi`` within 0.2 of
``pi / 2``, where the squash's derivative vanishes); then L-BFGS from the stored policy, and
from ``--fresh`` new policies drawn as the agent draws them, each for ``--iterations``
iterations; then the real return of each searched policy on ``--episodes`` episodes of the
task. A fresh policy that predicts (and scores) much better than the continued one says that
the search, not the model, holds the run back; if none does, more restarts will not help.
Prints a table and writes the raw numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.build import build  # noqa: E402
from pets.checkpoint import CheckpointError, checkpoint_path, load_checkpoint, load_latest_checkpoint  # noqa: E402
from pets.config import load_config  # noqa: E402
from pets.control.pilco import optimize_policy  # noqa: E402
from pets.rollout import run_episode, scratch_buffer  # noqa: E402
from pets.tasks import get_task  # noqa: E402
from pets.video import close_env  # noqa: E402


def flat_fraction(policy: torch.nn.Module) -> float:
    """The share of the RBF policy's centres whose pre-squash output sits where the squash is
    flat (within 0.2 of pi/2 modulo pi); nan for other policies."""
    if not hasattr(policy, "centres"):
        return math.nan
    with torch.no_grad():
        distance = (policy.pre_squash(policy.centres).abs() % math.pi - math.pi / 2).abs()
        return float((distance < 0.2).double().mean())


def restore_problem(run: Path, trial: int | None, overrides: tuple[str, ...] = ()):
    """A PILCO run's checkpoint (trial ``trial``'s, or the latest) rebuilt as training left it:
    ``(parts, state, checkpoint path, start distribution)``, the config's overrides on top.
    Raises ``CheckpointError`` where there is no such checkpoint."""
    cfg = load_config(run / "config.yaml", ["progress=false", "video_every=0", *overrides])
    if trial is None:
        state, checkpoint = load_latest_checkpoint(run)
    else:
        checkpoint = checkpoint_path(run, trial)
        state = load_checkpoint(checkpoint)
    parts = build(cfg, get_task(cfg.task))
    parts.model.load_state_dict(state["model"])
    parts.agent.load_state_dict(state["agent"])
    parts.buffer.load_state_dict(state["buffer"])
    return parts, state, checkpoint, parts.agent.start_distribution(parts.buffer.transitions())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--trial", type=int, default=None,
                        help="the checkpoint of this trial (default: the run's latest)")
    parser.add_argument("--fresh", type=int, default=6, help="fresh policies to search from")
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=5, help="real episodes per searched policy")
    parser.add_argument("--seed", type=int, default=0, help="draws of the fresh policies")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "policy_search_restarts.json")
    args = parser.parse_args()

    try:
        parts, state, checkpoint, start = restore_problem(args.run, args.trial)
    except CheckpointError as error:
        parser.error(str(error))
    agent = parts.agent
    agent.generator.manual_seed(args.seed)

    def objective_of(policy):  # the agent's own objective: its config's noise settings, compiled or not
        return agent.objective(start, policy)

    def real_return(policy) -> float:
        agent.policy = policy
        returns = [run_episode(parts.env, agent, scratch_buffer(parts.env, parts.max_steps), parts.max_steps,
                               seed=20_000 + e)["eval/return"] for e in range(args.episodes)]
        return float(np.mean(returns))

    def write() -> None:  # after every row: a search stopped half-way keeps what it measured
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"run": str(args.run), "checkpoint": checkpoint.name, "rows": rows,
                                        "iterations": args.iterations, "episodes": args.episodes}, indent=2) + "\n")

    stored = agent.policy
    value = objective_of(stored)()
    value.backward()
    gradient_norm = float(torch.cat([p.grad.reshape(-1) for p in stored.parameters()]).norm())
    stored.zero_grad()
    rows = [{"start": "stored policy, as its trial ran", "predicted_cost": float(value.detach()),
             "gradient_norm": gradient_norm, "flat_fraction": flat_fraction(stored), "seconds": 0.0,
             "real_return": real_return(stored)}]
    write()
    candidates = [("stored policy, searched again", stored)]
    candidates += [(f"fresh policy {i}", agent._new_policy(start)) for i in range(args.fresh)]
    for name, policy in candidates:
        began = time.perf_counter()
        search = optimize_policy(policy, objective_of(policy), args.iterations)
        predicted = search.value
        rows.append({"start": name, "predicted_cost": predicted, "gradient_norm": math.nan,
                     "flat_fraction": flat_fraction(policy), "seconds": time.perf_counter() - began,
                     "real_return": real_return(policy), "search_iterations": search.iterations,
                     "search_evaluations": search.evaluations, "search_stop": search.stop,
                     "search_gradient": search.gradient})
        print(f"  {name}: predicted {predicted:.2f}, real {rows[-1]['real_return']:.2f} ({search.iterations} "
              f"iterations, {search.evaluations} evaluations, stop: {search.stop}, largest gradient entry "
              f"{search.gradient:.3g})", file=sys.stderr)
        write()
    close_env(parts.env)

    print(f"{args.run} ({checkpoint.name}, {state['next_trial']} trials), horizon {agent.horizon}, "
          f"{args.iterations} L-BFGS iterations per search")
    print(f"{'start':<34} {'predicted cost':>14} {'|grad|':>9} {'flat tops':>9} {'real return':>11} {'s':>6}")
    for r in rows:
        print(f"{r['start']:<34} {r['predicted_cost']:>14.2f} {r['gradient_norm']:>9.3g} "
              f"{r['flat_fraction']:>9.2f} {r['real_return']:>11.2f} {r['seconds']:>6.0f}")


if __name__ == "__main__":
    main()
