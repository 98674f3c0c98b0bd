"""Dynamics models behind one seam (``pets.models.base``): fit on transitions, then give the
planner a view that steps batches of states under batches of actions.

``MODELS`` names them for the config (``model.type``): each entry builds a model for a task,
``(obs_dim, act_dim, cfg: ModelConfig, task, seed) -> DynamicsModel``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from pets.models.ensemble import EnsembleModel
from pets.models.gp_dynamics import GPDynamics

if TYPE_CHECKING:
    from pets.config import ModelConfig
    from pets.models.base import DynamicsModel
    from pets.tasks import Task


def ensemble_for_task(obs_dim: int, act_dim: int, cfg: ModelConfig, task: Task, seed: int) -> EnsembleModel:
    """The Gaussian-MLP ensemble (members and outputs from ``cfg.type``); it learns the reward
    (and, if asked, the termination) where the task has no function for it."""
    return EnsembleModel(obs_dim, act_dim, cfg, task.obs_preprocess, learn_reward=task.reward_fn is None,
                         learn_termination=task.termination_fn is None and cfg.learn_termination,
                         static_obs=task.static_obs, holdout_salt=seed)


def gp_for_task(obs_dim: int, act_dim: int, cfg: ModelConfig, task: Task, seed: int) -> GPDynamics:
    """PILCO's GP model; the task's reward must be given (a GP learns no reward here)."""
    return GPDynamics(obs_dim, act_dim, cfg, task.angles, seed)


ModelBuilder = Callable[[int, int, "ModelConfig", "Task", int], "DynamicsModel"]

MODELS: dict[str, ModelBuilder] = {
    "PE": ensemble_for_task,  # probabilistic ensemble (Chua et al.)
    "P": ensemble_for_task,  # one probabilistic network
    "DE": ensemble_for_task,  # deterministic ensemble
    "D": ensemble_for_task,  # one deterministic network
    "GP": gp_for_task,  # exact GPs, one per observation entry (PILCO)
}
