"""Agents: model-predictive control with CEM, and uniform random actions."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from pets.config import PlannerConfig
from pets.dynamics import DynamicsModel
from pets.optimizers import OPTIMIZERS
from pets.propagation import rollout_returns
from pets.tasks import Task


class RandomAgent:
    def __init__(self, lower: np.ndarray, upper: np.ndarray, generator: np.random.Generator):
        self.lower, self.upper, self.generator = lower, upper, generator

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.generator.uniform(self.lower, self.upper)


class MPCAgent:
    """Replans every step with the optimiser ``cfg.optimizer`` names (``pets.optimizers.OPTIMIZERS``);
    warm-starts from the last solution shifted by one step (and from whatever else the optimiser
    kept, e.g. iCEM's elites, shifted likewise)."""

    def __init__(self, model: DynamicsModel, task: Task, cfg: PlannerConfig,
                 lower: np.ndarray, upper: np.ndarray, generator: torch.Generator):
        self.model, self.task, self.cfg, self.generator = model, task, cfg, generator
        device = generator.device
        self.lower = torch.as_tensor(lower, dtype=torch.float32, device=device)
        self.upper = torch.as_tensor(upper, dtype=torch.float32, device=device)
        self.initial_std = ((self.upper - self.lower) / 4).expand(cfg.horizon, -1)
        self.middle = ((self.upper + self.lower) / 2).expand(cfg.horizon, -1)
        self.dtype = torch.bfloat16 if cfg.precision == "bfloat16" else torch.float32
        self.mean = self.middle.clone()
        self.previous_elites: Tensor | None = None
        self.candidates_evaluated = 0
        """Action sequences scored so far (each ``horizon`` model steps x particles)."""

    def reset(self) -> None:
        self.mean = self.middle.clone()
        self.previous_elites = None

    def objective(self, obs: np.ndarray) -> Callable[[Tensor], Tensor]:
        """Scores candidate sequences ``[n, horizon, act_dim]`` from ``obs``: their mean return
        over particles propagated through the model."""
        self.model.eval()
        state = torch.as_tensor(obs, dtype=torch.float32, device=self.model.device)
        view = self.model.planning_view(self.dtype)
        cfg = self.cfg

        def objective(candidates: Tensor) -> Tensor:
            return rollout_returns(view, self.task, state, candidates, mode=cfg.propagation,
                                   particles=cfg.particles, generator=self.generator)
        return objective

    def plan(self, obs: np.ndarray) -> Tensor:
        """The planned action sequence ``[horizon, act_dim]`` from ``obs [obs_dim]`` (for iCEM this
        also keeps the final elites, shifted, for the next step)."""
        cfg = self.cfg
        score = self.objective(obs)

        def objective(candidates: Tensor) -> Tensor:
            self.candidates_evaluated += len(candidates)
            return score(candidates)

        plan = OPTIMIZERS[cfg.optimizer](objective, self.mean, self.initial_std, self.lower, self.upper, cfg=cfg,
                                         generator=self.generator, warm=self.previous_elites)
        self.previous_elites = None if plan.warm is None else self._shift(plan.warm)
        return plan.solution

    def _shift(self, sequences: Tensor) -> Tensor:
        """Drop the first step of ``[..., horizon, act]`` sequences; append the middle of the action range."""
        tail = self.middle[:1].expand(*sequences.shape[:-2], 1, -1)
        return torch.cat([sequences[..., 1:, :], tail], dim=-2)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        solution = self.plan(obs)
        self.mean = self._shift(solution)
        return solution[0].cpu().numpy().astype(np.float64)
