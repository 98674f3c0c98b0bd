"""Model-predictive control: any optimiser (pets.planning.OPTIMIZERS) over any model's planning view."""

from __future__ import annotations

import platform
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor

from pets.config import PlannerConfig
from pets.models.base import DynamicsModel
from pets.planning import OPTIMIZERS
from pets.planning.chance import feasibility_first_scores, is_feasible
from pets.planning.propagation import rollout_outcomes
from pets.planning.refine import fixed_draw_returns, refine_sequences
from pets.tasks import Task


def native_bfloat16(device: torch.device) -> bool | None:
    """Whether ``device`` multiplies bfloat16 matrices in hardware: an NVIDIA GPU of compute
    capability 8 or more (Ampere on; older ones emulate it) or an AMD GPU, an x86 CPU with AMX
    tiles or AVX512-BF16 (torch.cpu's own probes). None where this cannot tell (another device,
    an ARM CPU, a torch without the probes). On an x86 CPU without them torch emulates bf16
    matmuls, far slower than float32 (1.2 GFLOP/s at 256 x 256 and 0.28 at 2048 x 2048 against
    121 in fp32 on an AVX2 EPYC, docs/results.md)."""
    if device.type == "cuda":
        return torch.version.hip is not None or torch.cuda.get_device_capability(device)[0] >= 8
    if device.type != "cpu" or platform.machine().lower() not in ("x86_64", "amd64", "i686", "x86"):
        return None
    probes = [getattr(torch.cpu, name, None) for name in ("_is_amx_tile_supported", "_is_avx512_bf16_supported")]
    if not all(probes):
        return None
    return any(probe() for probe in probes)


def planning_dtype(precision: str, device: torch.device) -> torch.dtype:
    """``planner.precision`` as the dtype of the planning matmuls. ``auto``: bfloat16 where the
    device does it natively (``native_bfloat16``), else float32 (also where that is unknown).
    An explicit bfloat16 is kept, with a warning where the device is known to emulate it."""
    if precision == "auto":
        return torch.bfloat16 if native_bfloat16(device) else torch.float32
    if precision == "bfloat16":
        if native_bfloat16(device) is False:
            warnings.warn(f"planner.precision=bfloat16: this {device.type} has no native bf16 matmul, so "
                          "planning runs far slower than in float32; use planner.precision=auto or float32",
                          stacklevel=2)
        return torch.bfloat16
    return torch.float32


class MPCAgent:
    """Replans every step with the optimiser ``cfg.optimizer`` names (``pets.planning.OPTIMIZERS``);
    warm-starts from the last solution shifted by one step (and from whatever else the optimiser
    kept, e.g. iCEM's elites, shifted likewise). With ``cfg.chance_constraint`` candidates are
    scored feasible first (``pets.planning.chance``)."""

    def __init__(self, model: DynamicsModel, task: Task, cfg: PlannerConfig,
                 lower: np.ndarray, upper: np.ndarray, generator: torch.Generator):
        if cfg.chance_constraint and not task.constraints:
            raise ValueError(f"planner.chance_constraint: task {task.name!r} declares no state constraints")
        self.model, self.task, self.cfg, self.generator = model, task.planning_task(cfg.reward), cfg, generator
        device = generator.device
        self.lower = torch.as_tensor(lower, dtype=torch.float32, device=device)
        self.upper = torch.as_tensor(upper, dtype=torch.float32, device=device)
        self.initial_std = ((self.upper - self.lower) / 4).expand(cfg.horizon, -1)
        self.middle = ((self.upper + self.lower) / 2).expand(cfg.horizon, -1)
        self.dtype = planning_dtype(cfg.precision, device)
        self.reset()  # the warm start and the episode's refinement counts
        self.candidates_evaluated = 0
        """Action sequences scored so far (each ``horizon`` model steps x particles)."""

    def reset(self) -> None:
        self.mean = self.middle.clone()
        self.previous_elites: Tensor | None = None
        self.refined = {"steps": 0, "won": 0, "gain": 0.0, "gain_steps": 0}
        """This episode's refinement counts (``planner.refine``), for ``episode_report``."""

    def update(self, data) -> dict[str, float]:
        """Nothing to improve between trials: MPC plans afresh on the model at every step."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """What outlives an episode: the planner's random stream and the candidates counted."""
        return {"candidates_evaluated": self.candidates_evaluated, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.candidates_evaluated = int(state["candidates_evaluated"])
        self.generator.set_state(state["generator"])

    def objective(self, obs: np.ndarray) -> Callable[[Tensor], Tensor]:
        """Scores candidate sequences ``[n, horizon, act_dim]`` from ``obs``: their mean return
        over particles propagated through the model (under a chance constraint, feasible
        candidates keep it and infeasible ones rank below them, ``cfg.infeasible_order``)."""
        state = torch.as_tensor(obs, dtype=torch.float32, device=self.model.device)
        view = self.model.planning_view(self.dtype)
        return lambda candidates: self._scores(view, state, candidates, self.generator)

    def _scores(self, view, state: Tensor, candidates: Tensor, generator: torch.Generator) -> Tensor:
        cfg = self.cfg
        outcome = rollout_outcomes(view, self.task, state, candidates, mode=cfg.propagation, particles=cfg.particles,
                                   generator=generator, violations=cfg.chance_constraint)
        if outcome.violation is None:
            return outcome.returns
        by = outcome.violation_by_step if cfg.infeasible_order == "safe_steps" else outcome.violation
        return feasibility_first_scores(outcome.returns, by, cfg.delta)

    def plan(self, obs: np.ndarray) -> Tensor:
        """The planned action sequence ``[horizon, act_dim]`` from ``obs [obs_dim]`` (for iCEM this
        also keeps the final elites, shifted, for the next step)."""
        cfg = self.cfg
        score = self.objective(obs)
        best: dict[str, Tensor] = {}  # under a chance constraint: the best candidate scored

        def objective(candidates: Tensor) -> Tensor:
            self.candidates_evaluated += len(candidates)
            scores = score(candidates)
            if cfg.chance_constraint and len(scores) and (not best or scores.max() > best["score"]):
                best["score"], best["sequence"] = scores.max(), candidates[scores.argmax()].clone()
            return scores

        plan = OPTIMIZERS[cfg.optimizer](objective, self.mean, self.initial_std, self.lower, self.upper, cfg=cfg,
                                         generator=self.generator, warm=self.previous_elites)
        self.previous_elites = None if plan.warm is None else self._shift(plan.warm)
        solution = plan.solution
        if cfg.chance_constraint and best:
            # CEM's elite mean and MPPI's weighted sequence are never scored themselves, and an
            # average of safe plans need not be safe: execute it if it is feasible, else the best
            # candidate scored where that one is feasible or (none is) violates less.
            best_score, best_sequence = best["score"], best["sequence"]
            solution_score = objective(solution[None])[0]
            if not is_feasible(solution_score) and (is_feasible(best_score) or solution_score < best_score):
                solution = best_sequence
        if cfg.refine.steps:
            solution = self._refine(obs, solution, plan.warm)
        return solution

    def _refine(self, obs: np.ndarray, solution: Tensor, elites: Tensor | None) -> Tensor:
        """Of ``solution [horizon, act]`` and the refinements (``pets.planning.refine``) of it and
        of ``elites [k, horizon, act]``, the one that scores highest on draws common to all of
        them (each scored alone from the same seed: the same members and noise for every plan),
        independent of the draws the refinement ascended on. All in float32, whatever
        ``planner.precision``: bfloat16's rounding could swamp the small gains sought."""
        cfg = self.cfg
        state = torch.as_tensor(obs, dtype=torch.float32, device=self.model.device)
        view = self.model.planning_view(torch.float32)
        device = self.generator.device
        refine_seed, compare_seed = torch.randint(2**62, (2,), generator=self.generator, device=device).tolist()
        returns = fixed_draw_returns(view, self.task, state, mode=cfg.propagation, particles=cfg.particles,
                                     seed=refine_seed)
        starts = solution[None]
        if elites is not None:  # iCEM executes its best candidate, usually also its first elite
            starts = torch.cat([starts, elites[~(elites == solution).flatten(1).all(1)]])
        refined = refine_sequences(returns, starts, self.lower, self.upper, steps=cfg.refine.steps, lr=cfg.refine.lr)
        choices = torch.cat([solution[None], refined])
        scores = torch.cat([self._scores(view, state, choice[None], torch.Generator(device).manual_seed(compare_seed))
                            for choice in choices])
        self.candidates_evaluated += len(choices)
        chosen = int(scores.argmax())
        self.refined["steps"] += 1
        self.refined["won"] += chosen > 0
        if is_feasible(scores[:2]).all() and torch.isfinite(scores[:2]).all():  # the solution against its refinement
            self.refined["gain"] += (scores[1] - scores[0]).item()
            self.refined["gain_steps"] += 1
        return choices[chosen]

    def episode_report(self, observed: np.ndarray) -> tuple[dict[str, float], dict[str, Any]]:
        """After a trial, with ``planner.refine``: the fraction of steps at which a refined plan
        was executed, and the mean over steps of the predicted return of the solution's own
        refinement less the solution's (on the common draws, where both were feasible: negative
        where refinement fitted its own draws rather than the model)."""
        if not self.cfg.refine.steps:
            return {}, {}
        steps = max(self.refined["steps"], 1)
        return {"planner/refined_fraction": self.refined["won"] / steps,
                "planner/refine_return_gain": self.refined["gain"] / max(self.refined["gain_steps"], 1)}, {}

    def _shift(self, sequences: Tensor) -> Tensor:
        """Drop the first step of ``[..., horizon, act]`` sequences; append the middle of the action range."""
        tail = self.middle[:1].expand(*sequences.shape[:-2], 1, -1)
        return torch.cat([sequences[..., 1:, :], tail], dim=-2)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        solution = self.plan(obs)
        self.mean = self._shift(solution)
        return solution[0].cpu().numpy().astype(np.float64)
