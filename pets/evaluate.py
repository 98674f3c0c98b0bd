"""Score a trained run:
``python -m pets.evaluate RUN_DIR --episodes N [--video out.mp4] [planner.KEY=VALUE ...]``.

Loads the run's config and its last good checkpoint, runs ``N`` fresh episodes of its
controller (their data is not kept), and prints the mean and standard deviation of the return
(and the success rate on goal tasks, the violation rate on constrained ones, and the mean of
what the agent reports of each episode, as training logs it: e.g.
``planner/refined_fraction``). ``--video`` writes the first episode as MP4 (or GIF, by
extension). ``planner.*`` overrides plan with the trained model under other planner settings
(e.g. ``planner.iterations=8``; MPC runs), ``threads=N`` and ``device=...`` say where; other
keys would not match the checkpoint and are refused.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import pets  # noqa: F401  (registers pets/ envs)
from pets.build import build
from pets.checkpoint import CheckpointError, load_latest_checkpoint
from pets.config import ConfigError, load_config
from pets.rollout import FrameRecorder, run_episode, scratch_buffer
from pets.tasks import UnsupportedTaskError, get_task
from pets.video import close_env

EVALUATION_KEYS = ("planner.", "threads=", "device=", "progress=")
"""What an evaluation may change in the run's config: how it plans and where it runs."""
PER_EPISODE = (("eval/success", "successes", "success_rate"),
               ("eval/success_ever", "successes_ever", "success_ever_rate"),
               ("eval/violation", "violations", "violation_rate"))
"""The episodes' 0/1 metrics an evaluation lists and rates, where the task has them: (metric,
the summary's key for the list, its key for the rate)."""


def evaluate(run_dir: Path, episodes: int, seed: int = 10_000, video: Path | None = None,
             overrides: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """Mean and std of the return over ``episodes`` episodes from env seeds ``seed, seed + 1, ...``,
    with the run's config changed by ``overrides`` (``planner.KEY=VALUE``, ``threads=N``, ``device=...``,
    ``progress=...``)."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"{run_dir} is not a run directory (no config.yaml)")
    for override in overrides:
        if not override.startswith(EVALUATION_KEYS):
            raise ConfigError(f"{override!r}: only planner.*, threads, device and progress can change at evaluation "
                              "(the model and task are the checkpoint's)")
    cfg = load_config(run_dir / "config.yaml", ["progress=false", *overrides])
    if cfg.controller != "mpc" and any(override.startswith("planner.") for override in overrides):
        raise ConfigError(f"planner.* overrides: this run's controller is {cfg.controller!r}, which does not plan "
                          "with the MPC planner")
    task = get_task(cfg.task)
    state, checkpoint = load_latest_checkpoint(run_dir)
    parts = build(cfg, task, render=video is not None)  # env, model and agent as training built them
    try:
        parts.model.load_state_dict(state["model"])
        if "agent" in state:  # e.g. PILCO's policy (an MPC agent's state is its planner's counters)
            parts.agent.load_state_dict(state["agent"])
        results, reports, recorder = [], [], FrameRecorder() if parts.record_video else None
        for episode in range(episodes):
            callbacks = [recorder] if recorder and episode == 0 else []
            buffer = scratch_buffer(parts.env, parts.max_steps)
            results.append(run_episode(parts.env, parts.agent, buffer, parts.max_steps, seed=seed + episode,
                                       callbacks=callbacks))
            if hasattr(parts.agent, "episode_report"):  # what training logs after a trial (its figures aside)
                report, figures = parts.agent.episode_report(buffer.last_episode(int(results[-1]["eval/steps"])))
                reports.append(report)
                if figures:
                    import matplotlib.pyplot as plt

                    for figure in figures.values():
                        plt.close(figure)
        fps = parts.env.metadata.get("render_fps") or 30
    finally:
        close_env(parts.env)
        parts.threads.close()
    written = None
    if video:
        if recorder and recorder.frames:
            from pets.video import write_video

            written = write_video(video, recorder.frames, fps)
        else:
            print("no video written: off-screen rendering does not work here; the scores below stand",
                  file=sys.stderr)
    returns = np.array([r["eval/return"] for r in results])
    summary = {"checkpoint": checkpoint.name, "trained_trials": state["next_trial"] - 1, "episodes": episodes,
               "return_mean": float(returns.mean()), "return_std": float(returns.std()),
               "returns": returns.tolist(), "plan_ms_per_step": float(np.mean([r["time/plan_ms_per_step"]
                                                                              for r in results]))}
    if written is not None:
        summary["video"] = str(written)
    for key, per_episode, rate in PER_EPISODE:
        if key in results[0]:  # per episode, and the rate over them
            summary[per_episode] = [float(r[key]) for r in results]
            summary[rate] = float(np.mean(summary[per_episode]))
    if reports and reports[0]:  # the agent's own figures (e.g. planner/refined_fraction) per episode, their mean
        summary["agent"] = {key: [float(report[key]) for report in reports] for key in reports[0]}
        summary["agent_mean"] = {key: float(np.mean(values)) for key, values in summary["agent"].items()
                                 if not key.endswith("_total")}  # running totals have no mean
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pets.evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=10_000, help="env seed of the first episode")
    parser.add_argument("--video", type=Path, help="write the first episode to this .mp4 or .gif")
    parser.add_argument("--json", type=Path, help="also write the results here")
    parser.add_argument("overrides", nargs="*", metavar="planner.KEY=VALUE",
                        help="plan with other planner settings")
    args = parser.parse_intermixed_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    try:
        summary = evaluate(args.run_dir, args.episodes, args.seed, args.video, args.overrides)
    except (ConfigError, UnsupportedTaskError, CheckpointError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"{args.run_dir} ({summary['checkpoint']}, {summary['trained_trials']} trials trained)")
    print(f"return over {args.episodes} episodes: {summary['return_mean']:.2f} +- {summary['return_std']:.2f}"
          + (f"   success rate {summary['success_rate']:.2f} at the end, {summary['success_ever_rate']:.2f} at any step"
             if "success_rate" in summary else "")
          + (f"   violation rate {summary['violation_rate']:.2f}" if "violation_rate" in summary else ""))
    for key, mean in summary.get("agent_mean", {}).items():
        print(f"{key}: {mean:.4g} (mean over the episodes)")
    if "video" in summary:
        print(f"video: {summary['video']}")
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
