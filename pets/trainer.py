"""The PETS loop: random trials, then per trial fit the model, run MPC for an episode, store it.

Trial numbering: the random data-collection trials are numbered up to 0 (a single random
trial is trial 0); the MPC trials are 1, 2, ..., ``cfg.trials``. After every trial the
metrics are logged, then the buffer and a checkpoint (``pets.checkpoint``) are written, so a
run killed at any moment loses at most the trial in progress; ``Trainer.restore`` picks up
from a checkpoint and continues exactly as the uninterrupted run would have.
"""

from __future__ import annotations

import random
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

from pets.agent import MPCAgent, RandomAgent
from pets.buffer import FIELDS, ReplayBuffer
from pets.checkpoint import CheckpointError, save_checkpoint
from pets.config import Config, ConfigError, to_yaml
from pets.dynamics import DynamicsModel
from pets.logger import Logger
from pets.memory import check_memory
from pets.tasks import Task, UnsupportedTaskError
from pets.threads import ThreadBudget
from pets.video import choose_offscreen_backend, make_render_env, try_render


class Agent(Protocol):
    def reset(self) -> None: ...
    def act(self, obs: np.ndarray) -> np.ndarray: ...


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    """``auto``: the GPU where there is one, else the CPU. An explicit device this torch cannot
    use is a ``ConfigError``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            why = "was built without CUDA" if torch.version.cuda is None else "finds no CUDA device"
            raise ConfigError(f"config key 'device': {name} asked for, but this torch ({torch.__version__}) {why}; "
                              "use device=cpu or device=auto")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError(f"config key 'device': {name} asked for, but there are only "
                              f"{torch.cuda.device_count()} CUDA devices")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"config key 'device': {name} asked for, but MPS is not available here; use device=cpu")
    return device


def run_episode(env: gym.Env, agent: Agent, buffer: ReplayBuffer, max_steps: int, seed: int | None = None,
                frames: list[np.ndarray] | None = None, frame_stride: int = 1,
                progress: tqdm | None = None, on_step: Callable[[], None] | None = None) -> dict[str, float]:
    """Run one episode, storing every transition; returns its flat metrics. With ``frames``,
    every ``frame_stride``-th state is rendered into it (left empty where rendering fails)."""
    obs, _ = env.reset(seed=seed)
    agent.reset()
    total, plan_seconds, steps, info = 0.0, 0.0, 0, {}
    start = time.perf_counter()
    while steps < max_steps:
        if frames is not None and steps % frame_stride == 0:
            frame = try_render(env)
            if frame is None:
                frames.clear()
                frames = None
            else:
                frames.append(frame)
        steps += 1
        plan_start = time.perf_counter()
        action = agent.act(obs)
        plan_seconds += time.perf_counter() - plan_start
        next_obs, reward, terminated, truncated, info = env.step(action)
        buffer.add(obs, action, reward, next_obs, terminated)
        total += float(reward)
        obs = next_obs
        if progress is not None:
            progress.update(1)
        if on_step is not None:
            on_step()
        if terminated or truncated:
            break
    metrics = {"eval/return": total, "eval/steps": steps, "time/plan_ms_per_step": 1e3 * plan_seconds / steps,
               "time/env_steps_per_s": steps / (time.perf_counter() - start)}
    if "is_success" in info:  # goal-conditioned tasks: success at the episode's end
        metrics["eval/success"] = float(info["is_success"])
    return metrics


class Trainer:
    def __init__(self, cfg: Config, task: Task, make_env: Callable[..., gym.Env], run_dir: Path):
        self.cfg, self.task, self.run_dir = cfg, task, Path(run_dir)
        seed_everything(cfg.seed)  # before anything draws: weight init uses the global stream
        self.threads = ThreadBudget(cfg.threads)  # this run's share of the cores, kept up to date
        self.device = resolve_device(cfg.device)
        self.record_video = cfg.video_every > 0
        if self.record_video:
            backend, note = choose_offscreen_backend(gpu=self.device.type == "cuda")
            if backend is None:
                print(f"videos off: {note}", file=sys.stderr, flush=True)
                self.record_video = False
        try:
            self.env = make_render_env(make_env) if self.record_video else make_env()
        except (gym.error.DependencyNotInstalled, ImportError) as error:
            reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise UnsupportedTaskError(f"task {task.name!r} needs a package that is not installed: {reason}") from None
        space = self.env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise UnsupportedTaskError(f"task {task.name!r}: PETS plans over continuous actions, but the env's action "
                                       f"space is {space}")
        if not isinstance(self.env.observation_space, gym.spaces.Box) or len(self.env.observation_space.shape) != 1:
            raise UnsupportedTaskError(f"task {task.name!r}: PETS needs a flat vector observation, got "
                                       f"{self.env.observation_space}")
        obs_dim, act_dim = self.env.observation_space.shape[0], space.shape[0]
        self.max_steps = cfg.trial_length or self.env.spec.max_episode_steps or 1000
        # Refuse what cannot fit before allocating any of it (out: deltas + reward + termination, at most).
        in_dim = task.obs_preprocess(torch.zeros(1, obs_dim)).shape[-1] + act_dim
        check_memory(cfg, obs_dim, act_dim, in_dim, obs_dim + 2, (cfg.trials + cfg.random_trials) * self.max_steps,
                     self.device)
        self.buffer = ReplayBuffer(obs_dim, act_dim,
                                   capacity=(cfg.trials + cfg.random_trials) * self.max_steps)
        self.model = DynamicsModel(
            obs_dim, act_dim, cfg.model, task.obs_preprocess, learn_reward=task.reward_fn is None,
            learn_termination=task.termination_fn is None and cfg.model.learn_termination,
            static_obs=task.static_obs, holdout_salt=cfg.seed).to(self.device)
        # Independent, reproducible streams for each consumer of randomness.
        self.fit_rng = np.random.default_rng([cfg.seed, 1])
        self.random_agent = RandomAgent(space.low, space.high, np.random.default_rng([cfg.seed, 2]))
        self.planner_generator = torch.Generator(self.device).manual_seed(cfg.seed)
        self.agent = MPCAgent(self.model, task, cfg.planner, space.low, space.high, self.planner_generator)
        self.logger: Logger | None = None
        # Progress: what a checkpoint records besides weights and data.
        self.next_trial = 1 - cfg.random_trials
        self.history: list[dict[str, float]] = []
        self.epochs_logged = 0
        self.wall_s = 0.0

    def run(self, logger: Logger | None = None) -> list[dict[str, float]]:
        """The remaining trials; returns (and logs, if given a logger) one flat metrics dict per
        trial of the whole run, including those done before a resume."""
        self.logger = logger
        self.run_dir.mkdir(parents=True, exist_ok=True)
        cfg = self.cfg
        total_steps = (cfg.trials + cfg.random_trials) * self.max_steps
        with tqdm(total=total_steps, initial=int(len(self.buffer)), unit="step", dynamic_ncols=True,
                  disable=None if cfg.progress else True) as progress:
            for trial in range(self.next_trial, cfg.trials + 1):
                progress.set_description(f"trial {trial}/{cfg.trials}")
                start = time.perf_counter()
                metrics, frames = self._trial(trial, progress)
                self.wall_s += time.perf_counter() - start
                metrics |= {"time/env_steps": len(self.buffer), "time/trial_s": time.perf_counter() - start,
                            "time/wall_s": self.wall_s}
                self.history.append(metrics)
                if self.logger:
                    self.logger.trial(metrics)
                    if frames:
                        self.logger.video("video/episode", frames, self._video_fps(), trial)
                self.next_trial = trial + 1
                self._save()
                progress.set_postfix(ret=f"{metrics['eval/return']:.1f}")
        return self.history

    def close(self) -> None:
        """Free the env (and its renderer, while the GL libraries are still loaded); leave the
        machine's register of runs sharing the cores."""
        self.env.close()
        self.threads.close()

    def _trial(self, trial: int, progress: tqdm) -> tuple[dict[str, float], list[np.ndarray]]:
        cfg = self.cfg
        metrics: dict[str, float] = {"trial": trial}
        # Fit the model on everything collected so far (MPC trials only).
        if trial >= 1:
            fit_start = time.perf_counter()
            epochs = self.model.fit(self.buffer.transitions(), self.fit_rng, on_epoch=self.threads.refresh)
            self._log_epochs(epochs)
            metrics |= epochs[-1] | {"model/epochs": len(epochs), "time/train_s": time.perf_counter() - fit_start}
        # Act: random actions for the first trials, then MPC on the learned model.
        agent = self.agent if trial >= 1 else self.random_agent
        seed = cfg.seed if trial == 1 - cfg.random_trials else None  # env.reset(seed) once
        frames: list[np.ndarray] | None = None
        if self.record_video and trial >= 1 and trial % cfg.video_every == 0:
            frames = []
        metrics |= run_episode(self.env, agent, self.buffer, self.max_steps, seed, frames, self._frame_stride(),
                               progress, on_step=self.threads.refresh)
        if frames is not None and not frames:
            self.record_video = False  # rendering failed (warned once): do not try again
        if trial >= 1 and cfg.eval_episodes:
            metrics |= self._evaluate(cfg.eval_episodes)
        return metrics, frames or []

    def _evaluate(self, episodes: int) -> dict[str, float]:
        """Score the current agent on fresh episodes whose data is thrown away."""
        obs_dim, act_dim = self.buffer.data["obs"].shape[1], self.buffer.data["action"].shape[1]
        results = [run_episode(self.env, self.agent, ReplayBuffer(obs_dim, act_dim, capacity=self.max_steps),
                               self.max_steps) for _ in range(episodes)]
        metrics = {"eval/test_return_mean": float(np.mean([r["eval/return"] for r in results]))}
        if "eval/success" in results[0]:
            metrics["eval/test_success_rate"] = float(np.mean([r["eval/success"] for r in results]))
        return metrics

    def _log_epochs(self, epochs: list[dict[str, float]]) -> None:
        if self.logger:
            for epoch, metrics in enumerate(epochs, start=self.epochs_logged):
                self.logger.scalars({k.replace("model/", "model_epoch/"): v for k, v in metrics.items()
                                     if k.count("/") == 1}, epoch)
        self.epochs_logged += len(epochs)

    def _frame_stride(self) -> int:
        """Every how many steps a video frame is taken, for at most ``video_frames`` frames."""
        return max(1, -(-self.max_steps // self.cfg.video_frames))

    def _video_fps(self) -> float:
        return (self.env.metadata.get("render_fps") or 30) / self._frame_stride()

    # --- checkpoints -------------------------------------------------------------------------
    def _save(self) -> None:
        try:
            self.buffer.save(self.run_dir / "buffer.npz")
        except OSError as error:
            raise CheckpointError(f"could not write {self.run_dir / 'buffer.npz'}: {error.strerror or error}; "
                                  "the last checkpoint still holds the data up to the trial before") from error
        save_checkpoint(self.run_dir, self.next_trial - 1, self.state_dict())

    def state_dict(self) -> dict[str, Any]:
        """Everything the next trials depend on, as tensors, numbers and strings (loadable with
        ``torch.load(weights_only=True)``). The model's optimiser is rebuilt by every fit
        (``DynamicsModel.fit``), so no optimiser state lives across trials."""
        size = len(self.buffer)
        np_state = np.random.get_state()
        return {
            "config": to_yaml(self.cfg),
            "next_trial": self.next_trial,
            "history": self.history,
            "epochs_logged": self.epochs_logged,
            "wall_s": self.wall_s,
            "candidates_evaluated": self.agent.candidates_evaluated,
            "model": self.model.state_dict(),
            "buffer": {key: torch.from_numpy(self.buffer.data[key][:size].copy()) for key in FIELDS},
            "rng": {
                "python": random.getstate(),
                "numpy_global": (np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]),
                "torch_global": torch.get_rng_state(),
                "planner": self.planner_generator.get_state(),
                "fit": self.fit_rng.bit_generator.state,
                "random_agent": self.random_agent.generator.bit_generator.state,
                "env": self.env.unwrapped.np_random.bit_generator.state,
            },
        }

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from ``state_dict()``'s output; raises ``CheckpointError`` where it does not fit this run."""
        try:
            self.model.load_state_dict(state["model"])
            buffer, rng = state["buffer"], state["rng"]
            size = len(buffer["obs"])
            if size > self.buffer.capacity:
                raise ValueError(f"it holds {size} transitions, more than this config's {self.buffer.capacity}")
            for key in FIELDS:
                self.buffer.data[key][:size] = buffer[key].numpy()
            self.buffer.size = size
            self.next_trial, self.history = int(state["next_trial"]), list(state["history"])
            self.epochs_logged, self.wall_s = int(state["epochs_logged"]), float(state["wall_s"])
            self.agent.candidates_evaluated = int(state["candidates_evaluated"])
            random.setstate(rng["python"])
            name, keys, *rest = rng["numpy_global"]
            np.random.set_state((name, keys.numpy().astype(np.uint32), *rest))
            torch.set_rng_state(rng["torch_global"])
            self.planner_generator.set_state(rng["planner"])
            self.fit_rng.bit_generator.state = rng["fit"]
            self.random_agent.generator.bit_generator.state = rng["random_agent"]
            self.env.unwrapped.np_random.bit_generator.state = rng["env"]
        except (KeyError, ValueError, RuntimeError, TypeError) as error:
            raise CheckpointError(f"the checkpoint does not fit this run's config: {error}") from error
