"""One GP-MPC learning trial, step by step: what SLSQP did at every control step.

    python benchmarks/gp_mpc_trace.py --seed 1 threads=1
    python benchmarks/gp_mpc_trace.py --seed 1 gp_mpc.restarts=4 threads=1
    python benchmarks/gp_mpc_trace.py --run RUN_DIR --trial 5 threads=1

Runs the trainer itself (``pets.trainer.Trainer``) with the agent wrapped: from scratch on a
GP-MPC config (default ``configs/cartpole_pilco_wall_gpmpc.yaml``, ``--seed``, overrides last)
up to learning trial ``--trial`` (default 1), or, with ``--run``, from that run's checkpoint of
the trial before (exact resume: the run's own trial, same code, same machine, same threads).
At every step of that trial it records, before the solve, the objective (the plan's summed
expected cost) and its gradient's norm at the warm start (the last plan shifted), then the
SLSQP iterations the agent used, the action applied, the plan solved and the predicted states'
means and stds over the horizon under it (the GP as the agent planned on it; Zero-Var's stds
are 0), that plan's objective (its summed expected cost) beside the same cost at those
predicted means with the spread dropped (their gap: what the predicted spread adds to the
objective, or takes off it; none for Zero-Var), the env's reward and the observation after the
step; the table shows the first state entry's prediction at the horizon's end (the cart-pole's
cart position). A trial in which SLSQP stops after an iteration or two while the reward stays
at the cost's maximum is one where the cost is flat over the horizon at the warm start: there,
the warm start is what is applied; where the plans' predictions run far from the target, no
plan can bring it within reach. At a step where ``gp_mpc.restarts`` solves from random plans too
(the first), the cost is the warm start's and the iterations the applied solve's. Prints the
table; writes ``OUT/gp_mpc_trace.json`` (every step's row, and the trial's metrics as the
trainer logs them, ``gp_mpc/*`` included; its ``time/plan_ms_per_step`` includes the extra
evaluation at the warm start, so it is not the run's) and the replay's own run files under
``OUT/replay``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.build import build  # noqa: E402
from pets.checkpoint import CheckpointError, checkpoint_path, load_checkpoint  # noqa: E402
from pets.config import ConfigError, load_config  # noqa: E402
from pets.control.gp_mpc import GPMPCAgent, predict_states, summed_cost  # noqa: E402
from pets.tasks import TASKS  # noqa: E402
from pets.trainer import Trainer  # noqa: E402


class Recorder:
    """The agent, with what each step's solve started from, how many iterations it used, where
    its plan predicts the states go and that plan's cost with and without the predicted spread
    (the last episode's ``rows``); everything else is the agent's own."""

    def __init__(self, agent: GPMPCAgent):
        self.agent, self.rows = agent, []

    def __getattr__(self, name: str):
        return getattr(self.agent, name)

    def reset(self) -> None:
        self.agent.reset()
        self.rows = []

    def act(self, obs: np.ndarray) -> np.ndarray:
        agent = self.agent
        with torch.enable_grad():  # the agent's own problem at this step, at its warm start
            cost, _, gradient, _ = agent.evaluation(obs)(torch.as_tensor(agent.plan))
        iterations = agent.episode["iterations"]
        action = agent.act(obs)
        plan = np.concatenate([action[None], agent.plan[:-1]])  # the solved plan (agent.plan is it shifted)
        with torch.no_grad():
            means, covs = predict_states(torch.as_tensor(obs, dtype=torch.float64), torch.as_tensor(plan), agent.gp,
                                         tuple(agent.task.angles), variance=agent.cfg.variant != "zero_var")
            expected = float(summed_cost(means, covs, agent.task, agent.cfg.cost))
            at_means = float(summed_cost(means, torch.zeros_like(covs), agent.task, agent.cfg.cost))
        self.rows.append({"warm_cost": float(cost), "warm_gradient_norm": float(gradient.norm()),
                          "iterations": agent.episode["iterations"] - iterations, "action": action.tolist(),
                          "plan": plan.tolist(), "plan_mean": means.tolist(),
                          "plan_std": covs.diagonal(dim1=-2, dim2=-1).clamp_min(0).sqrt().tolist(),
                          "plan_cost": expected, "plan_cost_at_means": at_means})
        return action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "cartpole_pilco_wall_gpmpc.yaml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run", type=Path, help="a run directory: replay its trial --trial from its checkpoint")
    parser.add_argument("--trial", type=int, default=1, help="the learning trial to trace (from 1)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "gp_mpc_trace")
    parser.add_argument("overrides", nargs="*", help="config overrides, key=value")
    args = parser.parse_args()
    if args.trial < 1:
        raise SystemExit(f"--trial {args.trial}: learning trials count from 1")
    source = args.run / "config.yaml" if args.run else args.config
    try:
        cfg = load_config(source, [*([] if args.run else [f"seed={args.seed}"]), *args.overrides,
                                   f"trials={args.trial}"])
    except ConfigError as error:
        raise SystemExit(f"error: {error}") from None
    if cfg.controller != "gp_mpc":
        raise SystemExit(f"{source}: controller {cfg.controller!r}, not gp_mpc")
    trainer = Trainer(cfg, build(cfg, TASKS[cfg.task]), args.out / "replay")
    try:
        if args.run:
            path = checkpoint_path(args.run, args.trial - 1)
            try:
                trainer.restore(load_checkpoint(path))
            except (CheckpointError, FileNotFoundError) as error:
                kept = sorted(p.name for p in path.parent.glob("trial_*.pt"))
                raise SystemExit(f"--run {args.run} --trial {args.trial}: no usable checkpoint {path.name} "
                                 f"({error}); kept: {', '.join(kept) or 'none'}") from None
        recorder = Recorder(trainer.parts.agent)
        trainer.parts.agent = recorder
        metrics = trainer.run()[-1]
    finally:
        trainer.close()
    buffer, steps = trainer.parts.buffer, int(metrics["eval/steps"])
    first = len(buffer) - steps
    rows = [{**row, "reward": float(reward), "next_obs": next_obs.tolist()} for row, reward, next_obs in
            zip(recorder.rows, buffer.data["reward"][first:len(buffer)], buffer.data["next_obs"][first:len(buffer)])]
    name = args.run or args.config.name

    print(f"{name} seed {cfg.seed} {' '.join(args.overrides)}: trial {args.trial} after {first} transitions, "
          f"return {metrics['eval/return']:.2f}" + (f", violation {metrics['eval/violation']:.0f}"
                                                    if "eval/violation" in metrics else ""))
    print(f"{'step':>4} {'warm cost':>9} {'|grad| warm':>11} {'iters':>5} {'action':>7} {'plan cost':>9} "
          f"{'at means':>9} {'plan end x[0]':>14} {'reward':>7}  next obs")
    for step, row in enumerate(rows):
        end = f"{row['plan_mean'][-1][0]:.2f} +- {row['plan_std'][-1][0]:.2f}"
        print(f"{step:>4} {row['warm_cost']:>9.4f} {row['warm_gradient_norm']:>11.2e} {row['iterations']:>5} "
              f"{row['action'][0]:>7.2f} {row['plan_cost']:>9.4f} {row['plan_cost_at_means']:>9.4f} {end:>14} "
              f"{row['reward']:>7.3f}  {np.round(row['next_obs'], 2).tolist()}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gp_mpc_trace.json").write_text(json.dumps(
        {"config": str(name), "seed": cfg.seed, "trial": args.trial, "overrides": args.overrides,
         "transitions_before": first, "trial_return": metrics["eval/return"], "metrics": metrics,
         "steps": rows}, indent=1))
    print(f"raw numbers: {args.out / 'gp_mpc_trace.json'}")


if __name__ == "__main__":
    main()
