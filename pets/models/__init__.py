"""Dynamics models behind one seam (``pets.models.base``): fit on transitions, then give the
planner a view that steps batches of states under batches of actions.

``MODELS`` names them for the config (``model.type``): each entry builds a model for a task,
``(obs_dim, act_dim, cfg: ModelConfig, task, seed, dt) -> DynamicsModel``, where ``dt`` is the
env's control period in seconds (None where the env does not say).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from pets.models.ensemble import EnsembleModel
from pets.models.gp_dynamics import GPDynamics
from pets.models.vin_model import VINModel
from pets.tasks import UnsupportedTaskError

if TYPE_CHECKING:
    from pets.config import ModelConfig
    from pets.models.base import DynamicsModel
    from pets.tasks import Task


def ensemble_for_task(obs_dim: int, act_dim: int, cfg: ModelConfig, task: Task, seed: int,
                      dt: float | None = None) -> EnsembleModel:
    """The Gaussian-MLP ensemble (members and outputs from ``cfg.type``); it learns the reward
    (and, if asked, the termination) where the task has no function for it."""
    learns = task.reward_fn is None or (task.termination_fn is None and cfg.learn_termination)
    if cfg.rollout_steps > 1 and learns:
        raise UnsupportedTaskError(f"task {task.name!r}: model.rollout_steps={cfg.rollout_steps} rolls the model out "
                                   "on its own states, which needs the task's reward (and termination) function; "
                                   "this task has none, so the model learns it: use model.rollout_steps=1")
    return EnsembleModel(obs_dim, act_dim, cfg, task.obs_preprocess, learn_reward=task.reward_fn is None,
                         learn_termination=task.termination_fn is None and cfg.learn_termination,
                         static_obs=task.static_obs, holdout_salt=seed)


def gp_for_task(obs_dim: int, act_dim: int, cfg: ModelConfig, task: Task, seed: int,
                dt: float | None = None) -> GPDynamics:
    """PILCO's GP model; the task's reward must be given (a GP learns no reward here)."""
    return GPDynamics(obs_dim, act_dim, cfg, task.angles, seed)


def vin_for_task(obs_dim: int, act_dim: int, cfg: ModelConfig, task: Task, seed: int,
                 dt: float | None = None) -> VINModel:
    """Variational integrator networks (``pets.models.vin_model``): the task must say which
    observation entries are positions and velocities, and the env its control period."""
    what = f"task {task.name!r}: model.type={cfg.type}"
    if not task.positions or not task.velocities:
        raise UnsupportedTaskError(f"{what} needs the task to declare its generalised positions and velocities "
                                   "(pets.tasks.Task.positions, Task.velocities); this task declares none")
    if len(task.positions) != len(task.velocities) or sorted(task.positions + task.velocities) != list(
            range(obs_dim)):
        raise UnsupportedTaskError(f"{what} needs every one of the {obs_dim} observation entries to be a position "
                                   f"or its velocity, got positions {task.positions}, velocities {task.velocities}")
    if task.reward_fn is None:
        raise UnsupportedTaskError(f"{what} learns no reward: the task needs a reward function")
    if dt is None or not dt > 0:
        raise UnsupportedTaskError(f"{what} steps an integrator over the control period, but the env gives none "
                                   "(env.unwrapped.dt)")
    return VINModel(obs_dim, act_dim, cfg, task.positions, task.velocities, task.angles, dt, holdout_salt=seed)


ModelBuilder = Callable[[int, int, "ModelConfig", "Task", int, "float | None"], "DynamicsModel"]

MODELS: dict[str, ModelBuilder] = {
    "PE": ensemble_for_task,  # probabilistic ensemble (Chua et al.)
    "P": ensemble_for_task,  # one probabilistic network
    "DE": ensemble_for_task,  # deterministic ensemble
    "D": ensemble_for_task,  # one deterministic network
    "GP": gp_for_task,  # exact GPs, one per observation entry (PILCO)
    "VIN_PE": vin_for_task,  # ensemble of variational integrator networks (Saemundsson et al.)
    "VIN_P": vin_for_task,  # one variational integrator network
}
