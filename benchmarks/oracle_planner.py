"""What would this planner score with a perfect model? MPC on the simulator itself.

    python benchmarks/oracle_planner.py --config configs/halfcheetah.yaml --steps 1000 \
        --variant default --variant planner.horizon=30

Plans exactly as the config's MPC agent does (optimizer, population, elites, horizon,
iterations, warm starts), but scores every candidate sequence by replaying it in the MuJoCo
simulation itself from the env's true current state (``mujoco.rollout``, batched in C over
``--threads`` threads): ground-truth dynamics, one particle (the env is deterministic), the
task's own reward function on the simulated observations. The gap between this and a PETS
run with the same planner is what the learned model costs; the gap between planner sizes
here is what the planner alone can buy. Works for tasks whose observation is
``qpos ++ qvel`` (half-cheetah with its root x kept); checked at start. Episodes start from
env seed 20000, 20001, ...; where the env judges success (``info["is_success"]`` at the
episode's end) the rate over episodes is reported too, and the rate of episodes where it held at
any step (``eval/success_ever``: for the PILCO tasks, Kamthe & Deisenroth's rule). Writes ``OUT/oracle_planner.json`` as
it goes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import mujoco
import numpy as np
import torch
from mujoco import rollout

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from variants import variant_overrides  # noqa: E402

from pets.config import load_config  # noqa: E402
from pets.control.mpc import MPCAgent  # noqa: E402
from pets.rollout import run_episode, scratch_buffer  # noqa: E402
from pets.tasks import get_task  # noqa: E402

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


class SimulatorAgent(MPCAgent):
    """The config's MPC agent with the simulator in place of the learned model."""

    def __init__(self, env, task, cfg, generator: torch.Generator, threads: int):
        space = env.action_space
        super().__init__(None, task, cfg, space.low, space.high, generator)
        self.sim = env.unwrapped
        self.workers = [mujoco.MjData(self.sim.model) for _ in range(threads)]

    def objective(self, obs: np.ndarray):
        model, data, skip = self.sim.model, self.sim.data, self.sim.frame_skip
        start = np.empty(mujoco.mj_stateSize(model, STATE))
        mujoco.mj_getState(model, data, start, STATE)
        first = torch.as_tensor(obs, dtype=torch.float32)
        dims = model.nq + model.nv

        def objective(candidates: torch.Tensor) -> torch.Tensor:
            controls = np.repeat(candidates.double().cpu().numpy(), skip, axis=1)  # one action per env step
            states, _ = rollout.rollout(model, self.workers, start[None], controls,
                                        initial_warmstart=data.qacc_warmstart[None])
            # After each env step: qpos ++ qvel sit right after the time entry of the state.
            after = torch.as_tensor(states[:, skip - 1::skip, 1:1 + dims], dtype=torch.float32)
            path = torch.cat([first.expand(len(after), 1, -1), after], dim=1)
            return self.task.reward_fn(path[:, :-1], candidates, path[:, 1:]).sum(1)
        return objective


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, required=True)
    parser.add_argument("--variant", action="append", default=[],
                        help='space-separated planner.* overrides, or "default"; repeatable')
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "oracle_planner")
    args = parser.parse_args()
    variants = {variant: variant_overrides(parser, variant, configs=[args.config])
                for variant in args.variant or ["default"]}  # all checked before the first episode
    args.out.mkdir(parents=True, exist_ok=True)

    rows = []
    for variant, overrides in variants.items():
        cfg = load_config(args.config, overrides)
        if cfg.planner.refine.steps:
            parser.error("planner.refine differentiates through the model: the simulator here has no gradients")
        task = get_task(cfg.task)
        # The simulator is the model: observations must be its state (no sensor noise).
        env = task.make_env(noise_free=True)
        obs, _ = env.reset(seed=0)
        sim = env.unwrapped
        if not np.allclose(obs, np.concatenate([sim.data.qpos, sim.data.qvel])):
            parser.error(f"task {cfg.task!r}: its observation is not qpos ++ qvel, which this oracle needs")
        agent = SimulatorAgent(env, task, cfg.planner, torch.Generator().manual_seed(cfg.seed), args.threads)
        results = [run_episode(env, agent, scratch_buffer(env, args.steps), args.steps, seed=20_000 + episode)
                   for episode in range(args.episodes)]
        rows.append({"variant": variant, "returns": [r["eval/return"] for r in results],
                     "return_mean": float(np.mean([r["eval/return"] for r in results])),
                     "plan_ms_per_step": float(np.mean([r["time/plan_ms_per_step"] for r in results]))})
        if all("eval/success" in r for r in results):  # tasks that judge success (goal tasks, the PILCO swing-ups)
            rows[-1]["successes"] = [r["eval/success"] for r in results]
            rows[-1]["success_rate"] = float(np.mean(rows[-1]["successes"]))
            rows[-1]["successes_ever"] = [r["eval/success_ever"] for r in results]  # success at any step
            rows[-1]["success_ever_rate"] = float(np.mean(rows[-1]["successes_ever"]))
        print(f"{variant:<50} return {rows[-1]['return_mean']:8.1f}   plan {rows[-1]['plan_ms_per_step']:7.1f} ms/step"
              + (f"   success {rows[-1]['success_rate']:.2f} (any time {rows[-1]['success_ever_rate']:.2f})"
                 if "success_rate" in rows[-1] else ""), flush=True)
        (args.out / "oracle_planner.json").write_text(json.dumps(
            {"config": str(args.config), "steps": args.steps, "episodes": args.episodes, "rows": rows}, indent=1))

    print(f"\n{'variant (simulator as the model)':<50} {'return':>8} {'ms/step':>8} {'success':>8} {'any time':>8}")
    for row in rows:
        success, ever = ((f"{row['success_rate']:.2f}", f"{row['success_ever_rate']:.2f}") if "success_rate" in row
                         else ("n/a", "n/a"))
        print(f"{row['variant']:<50} {row['return_mean']:>8.1f} {row['plan_ms_per_step']:>8.1f} {success:>8} {ever:>8}")


if __name__ == "__main__":
    main()
