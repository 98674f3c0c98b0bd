"""How far ahead can a run's learned model be trusted?

    python benchmarks/model_horizon_error.py --run RUN_DIR --horizons 1 5 10 20 30
    python benchmarks/model_horizon_error.py --run VIN_RUN --episodes-of VIN_RUN MLP_RUN

Takes the run's newest checkpoint: its model was fitted before the last trial, so the last
trial's episode is data the model has never seen. ``--episodes-of`` replays the last trial of
each run named instead (runs of the same task; another run's trials are all unseen by this
model), so that two models can be scored on the same held-out episodes. From every
``--stride``-th state of each episode the model replays the episode's own actions open loop, each planning member on its
own (mean predictions, no sampling), and the predicted return of the next k steps (the task's
reward function on the predicted states) is compared with the true one. Reported per k:
the mean true k-step return, the members' mean absolute error, the error of the members'
average, the correlation over start states of predicted with true k-step returns, and how many
member rollouts went infinite or NaN (which make the errors NaN), in the planning precision
(bf16 or fp32) and in fp32. ``key=value`` overrides score the same fitted model another way
(``model.vin_substeps=10``: a VIN integrated in finer steps than it was fitted with).
Writes ``OUT/model_horizon_error.json``.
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

from pets.buffer import ReplayBuffer  # noqa: E402
from pets.checkpoint import load_latest_checkpoint  # noqa: E402
from pets.config import load_config  # noqa: E402
from pets.control.mpc import planning_dtype  # noqa: E402
from pets.models import MODELS  # noqa: E402
from pets.models.base import PlanningView  # noqa: E402
from pets.tasks import get_task  # noqa: E402


@torch.no_grad()
def open_loop_returns(model: PlanningView, task, obs: torch.Tensor, actions: torch.Tensor,
                      horizon: int) -> torch.Tensor:
    """obs ``[S, obs_dim]`` start states, actions ``[S, horizon, act]`` -> cumulative predicted
    returns ``[members, S, horizon]`` (entry k-1: the return of the first k steps)."""
    state = obs.expand(model.members, *obs.shape)
    steps = actions.transpose(0, 1).unsqueeze(1).expand(-1, model.members, -1, -1)
    states = [state]
    for t in range(horizon):
        mean, _ = model.distribution(states[-1], steps[t])
        states.append(model.advance(states[-1], mean)[0])
    states = torch.stack(states)  # [horizon + 1, members, S, obs]
    rewards = task.reward_fn(states[:-1], steps, states[1:])  # [horizon, members, S]
    return rewards.permute(1, 2, 0).cumsum(-1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 5, 10, 20, 30])
    parser.add_argument("--stride", type=int, default=5, help="start an open-loop replay every this many steps")
    parser.add_argument("--episodes-of", type=Path, nargs="+", default=None,
                        help="score on the last trial of each of these runs (default: the run's own)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "model_horizon_error")
    parser.add_argument("overrides", nargs="*",
                        help="key=value on the run's config that keep the model's parameters, to score the "
                             "same fitted model another way (e.g. model.vin_substeps=10)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    cfg = load_config(args.run / "config.yaml", ["video_every=0", "progress=false", *args.overrides])
    task = get_task(cfg.task)
    if task.reward_fn is None or task.termination_fn is not None:
        parser.error(f"task {cfg.task!r}: this check needs a reward function and no termination")
    state, path = load_latest_checkpoint(args.run)
    data = ReplayBuffer.load(args.run / "buffer.npz").transitions()
    obs_dim, act_dim = data.obs.shape[1], data.action.shape[1]
    env = task.make_env()
    dt = getattr(env.unwrapped, "dt", None)  # the control period, for models that integrate over it
    model = MODELS[cfg.model.type](obs_dim, act_dim, cfg.model, task, cfg.seed, dt)
    model.load_state_dict(state["model"])

    longest = max(args.horizons)
    sources = args.episodes_of or [args.run]
    obs_starts, action_windows, true_windows, lengths = [], [], [], []
    for source in sources:
        source_cfg = load_config(source / "config.yaml", ["video_every=0", "progress=false"])
        if source_cfg.task != cfg.task:
            parser.error(f"--episodes-of {source}: not a run of task {cfg.task!r}")
        length = source_cfg.trial_length or env.spec.max_episode_steps or 1000  # that run's trials, as build cut them
        if length < longest:
            parser.error(f"{source}: its trials have {length} steps, fewer than the longest horizon {longest}")
        lengths.append(length)
        episodes = data if source == args.run else ReplayBuffer.load(source / "buffer.npz").transitions()
        episode = slice(len(episodes.obs) - length, len(episodes.obs))
        obs = torch.as_tensor(episodes.obs[episode], dtype=torch.float32)
        action = torch.as_tensor(episodes.action[episode], dtype=torch.float32)
        true_rewards = task.reward_fn(obs, action, torch.as_tensor(episodes.next_obs[episode], dtype=torch.float32))
        starts = torch.arange(0, length - longest + 1, args.stride)
        windows = starts[:, None] + torch.arange(longest)  # [S, longest]
        obs_starts.append(obs[starts])
        action_windows.append(action[windows])
        true_windows.append(true_rewards[windows].cumsum(-1))  # [S, longest]
    start_obs, window_actions = torch.cat(obs_starts), torch.cat(action_windows)
    true_cumulative = torch.cat(true_windows)

    planning = str(planning_dtype(cfg.planner.precision, torch.device("cpu"))).removeprefix("torch.")  # here
    precisions = sorted({planning, "float32"})
    rows = []
    for precision in precisions:
        network = model.planning_view(getattr(torch, precision))
        predicted = open_loop_returns(network, task, start_obs, window_actions, longest)
        for k in args.horizons:
            truth, guess = true_cumulative[:, k - 1], predicted[..., k - 1]
            average = guess.mean(0)
            rows.append({"precision": precision, "k": k, "true_return_mean": truth.mean().item(),
                         "member_abs_error": (guess - truth).abs().mean().item(),
                         "average_abs_error": (average - truth).abs().mean().item(),
                         "correlation": float(np.corrcoef(average.numpy(), truth.numpy())[0, 1]),
                         # a member whose rollout went infinite or NaN makes the errors NaN: say how often
                         "diverged_member_rollouts": int((~torch.isfinite(guess)).sum())})

    print(f"checkpoint {path.name} of {args.run}: the last trial ({'/'.join(map(str, lengths))} steps) of "
          f"{len(sources)} run(s), "
          f"{len(start_obs)} starts\n")
    print(f"{'precision':<10} {'k':>3} {'true k-step return':>19} {'member |err|':>13} {'average |err|':>14} "
          f"{'corr':>6} {'diverged':>9}")
    for row in rows:
        print(f"{row['precision']:<10} {row['k']:>3} {row['true_return_mean']:>19.2f} {row['member_abs_error']:>13.2f} "
              f"{row['average_abs_error']:>14.2f} {row['correlation']:>6.3f} "
              f"{row['diverged_member_rollouts']:>4}/{network.members * len(start_obs)}")
    (args.out / "model_horizon_error.json").write_text(json.dumps(
        {"run": str(args.run), "checkpoint": path.name, "episodes_of": [str(s) for s in sources],
         "episode_steps_per_run": lengths, "starts": len(start_obs),
         "planning_dtype_here": planning,
         "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
