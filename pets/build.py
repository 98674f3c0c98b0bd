"""Config -> the parts of a run: the one place that knows every registry and every part.

``build(cfg, task)`` seeds, picks the device and the renderer, makes the env, checks that the
task suits a model-based planner and that the run fits in memory, and then builds the replay
buffer, the model (``pets.models.MODELS``), the random and the MPC agent, each with its own
random stream. The order of the draws is part of the result: same config, same parts.
"""

from __future__ import annotations

import random
import sys
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from pets.buffer import ReplayBuffer
from pets.config import Config, ConfigError
from pets.control.gp_mpc import GPMPCAgent
from pets.control.mpc import MPCAgent
from pets.control.pilco import PILCOAgent
from pets.control.random import RandomAgent
from pets.memory import check_memory
from pets.models import MODELS
from pets.models.base import DynamicsModel
from pets.tasks import Task, UnsupportedTaskError
from pets.threads import ThreadBudget
from pets.video import choose_offscreen_backend, make_render_env


@dataclass
class Parts:
    env: gym.Env
    model: DynamicsModel
    agent: MPCAgent | PILCOAgent | GPMPCAgent
    random_agent: RandomAgent
    buffer: ReplayBuffer
    device: torch.device
    max_steps: int
    """Env steps per trial."""
    fit_rng: np.random.Generator
    """Model fitting's stream (bootstrap resamples, shuffles)."""
    threads: ThreadBudget
    record_video: bool
    """Whether the env renders (videos on and a renderer works here)."""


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


def make_env(task: Task, make: Callable[..., gym.Env], render: bool) -> gym.Env:
    """The task's env (rendering off-screen if asked), checked for what a planner needs: a
    continuous action space and a flat vector observation."""
    try:
        env = make_render_env(make) if render else make()
    except (gym.error.DependencyNotInstalled, ImportError) as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise UnsupportedTaskError(f"task {task.name!r} needs a package that is not installed: {reason}") from None
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise UnsupportedTaskError(f"task {task.name!r}: PETS plans over continuous actions, but the env's action "
                                   f"space is {env.action_space}")
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        env.close()
        raise UnsupportedTaskError(f"task {task.name!r}: PETS needs a flat vector observation, got "
                                   f"{env.observation_space}")
    return env


def build(cfg: Config, task: Task, make: Callable[..., gym.Env] | None = None, *, render: bool | None = None
          ) -> Parts:
    """The parts of a run of ``cfg`` on ``task`` (``make`` defaults to ``task.make_env``;
    ``render`` to whether videos are on)."""
    seed_everything(cfg.seed)  # before anything draws: weight init uses the global stream
    device = resolve_device(cfg.device)
    record_video = cfg.video_every > 0 if render is None else render
    if record_video:
        backend, note = choose_offscreen_backend(gpu=device.type == "cuda")
        if backend is None:
            print(f"videos off: {note}", file=sys.stderr, flush=True)
            record_video = False
    env = make_env(task, make or task.make_env, record_video)
    try:  # whatever is refused below, the env is closed
        return _build_on(cfg, task, env, device, record_video)
    except BaseException:
        env.close()
        raise


def _build_on(cfg: Config, task: Task, env: gym.Env, device: torch.device, record_video: bool) -> Parts:
    space = env.action_space
    obs_dim, act_dim = env.observation_space.shape[0], space.shape[0]
    max_steps = cfg.trial_length or env.spec.max_episode_steps or 1000
    capacity = (cfg.trials + cfg.random_trials) * max_steps
    # Refuse what cannot fit before allocating any of it (out: deltas + reward + termination, at most).
    in_dim = task.obs_preprocess(torch.zeros(1, obs_dim)).shape[-1] + act_dim
    check_memory(cfg, obs_dim, act_dim, in_dim, obs_dim + 2, capacity, device)
    buffer = ReplayBuffer(obs_dim, act_dim, capacity=capacity)
    # The control period (seconds) for models that integrate over it; MuJoCo envs give it as dt.
    dt = getattr(env.unwrapped, "dt", None)
    model = MODELS[cfg.model.type](obs_dim, act_dim, cfg.model, task, cfg.seed, dt).to(device)
    # Independent, reproducible streams for each consumer of randomness.
    fit_rng = np.random.default_rng([cfg.seed, 1])
    random_agent = RandomAgent(space.low, space.high, np.random.default_rng([cfg.seed, 2]))
    planner_generator = torch.Generator(device).manual_seed(cfg.seed)
    if cfg.controller in ("pilco", "gp_mpc") and (task.saturating_cost is None or task.reward_fn is None):
        raise UnsupportedTaskError(f"task {task.name!r} has no analytic saturating cost: {cfg.controller} needs one "
                                   "(pets.tasks.Task.saturating_cost)")
    if cfg.controller == "pilco":
        if not np.allclose(space.low, -space.high):
            raise UnsupportedTaskError(f"task {task.name!r}: PILCO's squashed policy needs symmetric action bounds")
        agent = PILCOAgent(model, task, cfg.pilco, space.low, space.high, max_steps,
                           torch.Generator().manual_seed(cfg.seed))
    elif cfg.controller == "gp_mpc":
        agent = GPMPCAgent(model, task, cfg.gp_mpc, space.low, space.high, seed=cfg.seed)
    else:
        agent = MPCAgent(model, task, cfg.planner, space.low, space.high, planner_generator)
    threads = ThreadBudget(cfg.threads)  # this run's share of the cores, kept up to date
    return Parts(env, model, agent, random_agent, buffer, device, max_steps, fit_rng, threads, record_video)
