"""GP-MPC (Kamthe & Deisenroth, "Data-efficient reinforcement learning with probabilistic model
predictive control", AISTATS 2018): at every control step, the action sequence ``[H, F]`` is
optimised through the GP's moment-matched predictions, under the action bounds and the task's
state constraints, by SLSQP with analytic gradients; the first action is applied.

One step is a deterministic map ``(mean [D], cov [D, D], action [F]) -> (next mean, next cov)``:
the action is known, so the GP input's Gaussian has zero variance in the action entries, and
the state part comes from the exact trig augmentation (``pets.control.pilco.gp_step`` does
the rest, as it does for PILCO's policy). The variants (``gp_mpc.variant``):

- ``var`` (GP-MPC-Var): chance constraints, ``P(state entry inside its box) >= 1 - delta`` at
  every predicted step, on the predicted Gaussian (``pets.constraints.gaussian_box_margins``);
- ``mean`` (GP-MPC-Mean): the same moments, the constraint on the predicted mean only;
- ``zero_var`` (Zero-Var): certainty-equivalent MPC: the GP's posterior mean propagated as a
  point, cost and constraint at it.

The objective is the sum over the horizon of the expected saturating cost
(``Task.saturating_cost``). Every transition of a trial enters the GP at once (the posterior
with the same hyperparameters; ``GPMPCAgent.observe``); the trainer's fit refits them between
trials.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import scipy.optimize
import torch
from torch import Tensor

from pets.config import GPMPCConfig
from pets.constraints import gaussian_box_margins
from pets.control.pilco import gp_step, saturating_cost
from pets.models.gp import ExactGP
from pets.models.gp_dynamics import gp_inputs
from pets.models.moments import Gaussian, trig_augment
from pets.models.sparse_gp import SparseGP
from pets.tasks import Task

VARIANTS = ("var", "mean", "zero_var")
SLSQP_ITERATION_LIMIT = 9
"""scipy's SLSQP exit mode for "Iteration limit reached"."""
FEASIBILITY_TOLERANCE = 1e-4
"""A plan whose smallest constraint margin is above minus this (entries' units) counts as feasible."""


def propagate_action(state: Gaussian, action: Tensor, gp: ExactGP, angles: tuple[int, ...]) -> Gaussian:
    """``N(m [D], S [D, D])`` and a known action ``[F]`` -> the moment-matched next state ``[D]``."""
    z = trig_augment(state.mean, state.cov, list(angles))
    F = len(action)
    zeros = torch.zeros(len(z.mean), F, dtype=z.cov.dtype)
    joint_cov = torch.cat([torch.cat([z.cov, zeros], 1), torch.cat([zeros.T, zeros[:F]], 1)], 0)
    return gp_step(state, Gaussian(torch.cat([z.mean, action.to(z.mean.dtype)]), joint_cov), gp, angles)


def propagate_mean(mean: Tensor, action: Tensor, gp: ExactGP, angles: tuple[int, ...]) -> Tensor:
    """Zero-Var's step: ``mean [D]`` plus the GP's posterior mean of the difference at
    ``(mean, action [F])``, ``[D]``. The squared distances are written out rather than taken
    from ``cdist``, whose gradient is undefined at a training input."""
    x = gp_inputs(mean, action.to(mean.dtype), angles)  # [D_in]
    scaled = (gp.inputs - x) * torch.exp(-gp.params.log_lengthscales)[:, None, :]  # [E, n, D_in]
    kernel = torch.exp(2 * gp.params.log_signal_std)[:, None] * torch.exp(-0.5 * scaled.square().sum(-1))
    return mean + (kernel * gp.beta).sum(-1)


def predict_states(start: Tensor, actions: Tensor, gp: ExactGP, angles: tuple[int, ...], variance: bool = True
                   ) -> tuple[Tensor, Tensor]:
    """From the observed state ``start [D]`` (no uncertainty) under ``actions [H, F]``: the
    predicted means ``[H, D]`` and covariances ``[H, D, D]`` of ``x_1 .. x_H`` (all zero
    without ``variance``: Zero-Var)."""
    D = len(start)
    state = Gaussian(start.double(), torch.zeros(D, D, dtype=torch.float64))
    means, covs = [], []
    for action in actions:
        if variance:
            state = propagate_action(state, action, gp, angles)
        else:
            state = Gaussian(propagate_mean(state.mean, action, gp, angles), state.cov)
        means.append(state.mean)
        covs.append(state.cov)
    return torch.stack(means), torch.stack(covs)


def plan_terms(start: Tensor, actions: Tensor, gp: ExactGP, task: Task, variant: str, delta: float,
               constrained: bool = True) -> tuple[Tensor, Tensor]:
    """The SLSQP problem at ``actions [H, F]``: the objective (the sum of the expected
    saturating costs of ``x_1 .. x_H``, a scalar) and the constraint margins ``[H * C]``
    (``>= 0`` where feasible; none where not ``constrained``)."""
    angles = tuple(task.angles)
    means, covs = predict_states(start, actions, gp, angles, variance=variant != "zero_var")
    cost = saturating_cost(angles, *task.saturating_cost)
    total = sum(cost(Gaussian(m, c)) for m, c in zip(means, covs))
    if not constrained or not task.constraints:
        return total, means.new_zeros(0)
    std = covs.diagonal(dim1=-2, dim2=-1).clamp_min(1e-12).sqrt()  # the clamp: sqrt's gradient at 0
    margins = gaussian_box_margins(means, std, task.constraints, delta if variant == "var" else None)
    return total, margins.reshape(-1)


class _Evaluations:
    """The problem as SLSQP asks for it (numpy, flat ``[H * F]``), evaluated once per point: the
    forward pass, then the objective's gradient and the constraint Jacobian together in one
    batched backward pass over their rows. Remembers the best point seen: the feasible one of
    lowest cost, else the least infeasible."""

    def __init__(self, terms: Callable[[Tensor], tuple[Tensor, Tensor]], shape: tuple[int, int]):
        self.terms, self.shape = terms, shape
        self.x: np.ndarray | None = None
        self.best: tuple[bool, float, np.ndarray] | None = None  # (feasible, score, x); lower score is better
        self.evaluations = 0

    def _at(self, x: np.ndarray) -> None:
        if self.x is not None and np.array_equal(x, self.x):
            return
        self.actions = torch.tensor(x, dtype=torch.float64).reshape(self.shape).requires_grad_(True)
        total, self.margins = self.terms(self.actions)
        if not torch.isfinite(total) or not torch.isfinite(self.margins).all():
            raise FloatingPointError("the predicted cost or constraints are not finite")
        if self.margins.requires_grad:
            # The objective's gradient and the constraint Jacobian in one batched backward pass
            # (SLSQP asks for both at almost every point it evaluates).
            outputs = torch.cat([total[None], self.margins])
            rows = torch.eye(len(outputs), dtype=outputs.dtype)
            grads = torch.autograd.grad(outputs, self.actions, rows, is_grads_batched=True)[0]
            self.gradient, self.jacobian = grads[0], grads[1:].reshape(len(self.margins), -1).numpy()
        else:
            self.gradient = torch.autograd.grad(total, self.actions)[0]
            self.jacobian = np.zeros((len(self.margins), self.actions.numel()))
        self.x, self.value = x.copy(), float(total.detach())
        self.evaluations += 1
        worst = float(self.margins.detach().min()) if len(self.margins) else 0.0
        feasible = worst >= -FEASIBILITY_TOLERANCE
        candidate = (feasible, self.value if feasible else -worst, self.x)
        if self.best is None or (candidate[0], -candidate[1]) > (self.best[0], -self.best[1]):
            self.best = candidate

    def objective(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        self._at(x)
        return self.value, self.gradient.reshape(-1).numpy()

    def constraints(self, x: np.ndarray) -> np.ndarray:
        self._at(x)
        return self.margins.detach().numpy()

    def constraint_jacobian(self, x: np.ndarray) -> np.ndarray:
        self._at(x)
        return self.jacobian


class PlanResult(NamedTuple):
    actions: np.ndarray
    """``[H, F]``: the plan to apply (its first action) and to warm-start from."""
    failed: bool
    """SLSQP broke down (a failed line search, incompatible constraints, a non-finite
    prediction) or ended on an infeasible point: ``actions`` is the best point seen. Running
    out of iterations on a feasible point is not a failure (``iteration_limit``)."""
    iterations: int
    iteration_limit: bool
    """SLSQP used up its iterations (the best point seen is applied)."""
    evaluations: int
    """Points at which the cost and constraints were evaluated (forward passes)."""
    message: str


def solve_plan(terms: Callable[[Tensor], tuple[Tensor, Tensor]], warm: np.ndarray, lower: np.ndarray,
               upper: np.ndarray, iterations: int, tolerance: float) -> PlanResult:
    """SLSQP on ``terms`` (``plan_terms`` at fixed start) from ``warm [H, F]`` within the action
    bounds ``[F]``. Where SLSQP does not succeed, ends infeasible or breaks down (a non-finite
    prediction, a singular matrix), the result is the best point it evaluated (the warm start is
    the first) and ``failed`` is set."""
    shape = warm.shape
    evaluations = _Evaluations(terms, shape)
    bounds = scipy.optimize.Bounds(np.tile(lower, shape[0]), np.tile(upper, shape[0]))
    x0 = np.clip(warm.reshape(-1), bounds.lb, bounds.ub)
    constraints = [{"type": "ineq", "fun": evaluations.constraints, "jac": evaluations.constraint_jacobian}]
    try:
        evaluations.constraints(x0)  # also tells whether there are any
        result = scipy.optimize.minimize(
            evaluations.objective, x0, jac=True, method="SLSQP", bounds=bounds,
            constraints=constraints if len(evaluations.margins) else (),
            options={"maxiter": iterations, "ftol": tolerance})
    except (ArithmeticError, ValueError, RuntimeError) as error:  # torch's LinAlgError is a RuntimeError
        best = evaluations.best
        actions = x0 if best is None else best[2]
        return PlanResult(actions.reshape(shape), True, 0, False, evaluations.evaluations,
                          f"{type(error).__name__}: {error}")
    x = np.clip(result.x, bounds.lb, bounds.ub)
    margins = evaluations.constraints(x)
    feasible = not len(margins) or margins.min() >= -FEASIBILITY_TOLERANCE
    if result.success and feasible:
        return PlanResult(x.reshape(shape), False, result.nit, False, evaluations.evaluations, result.message)
    # Out of iterations on a feasible point is the budget of real-time MPC, not a failure; the
    # best point seen is applied either way.
    budget = result.status == SLSQP_ITERATION_LIMIT and evaluations.best[0]
    return PlanResult(evaluations.best[2].reshape(shape), not budget, result.nit,
                      result.status == SLSQP_ITERATION_LIMIT, evaluations.evaluations,
                      result.message if feasible else f"infeasible ({result.message})")


class GPMPCAgent:
    """Plans with ``solve_plan`` at every step, warm-started from the last plan shifted by one
    step (its last action repeated); every observed transition enters the GP's posterior at
    once. Each episode starts from the model as the trainer fitted it."""

    def __init__(self, model, task: Task, cfg: GPMPCConfig, lower: np.ndarray, upper: np.ndarray):
        if task.saturating_cost is None:
            raise ValueError(f"task {task.name!r} has no analytic saturating cost: GP-MPC needs one")
        self.model, self.task, self.cfg = model, task, cfg
        self.lower, self.upper = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
        self.middle = (self.lower + self.upper) / 2
        self.failures_total = 0
        self.reset()

    def reset(self) -> None:
        self.gp: ExactGP | None = getattr(self.model, "gp", None)
        self.plan = np.tile(self.middle, (self.cfg.horizon, 1))
        self.previous: tuple[np.ndarray, np.ndarray] | None = None  # (obs, action) awaiting its outcome
        self.episode = {"failures": 0, "iteration_limits": 0, "steps": 0, "iterations": 0, "solve_s": 0.0}

    def update(self, data) -> dict[str, float]:
        """Nothing to search between trials: the plan is made afresh on the fitted GP at every step."""
        self.gp = self.model.gp
        return {}

    def observe(self, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> None:
        """Add one transition to the GP's posterior, the hyperparameters kept. A sparse GP keeps
        its inducing inputs too and takes the point into its data (FITC over all of it)."""
        obs_t, next_t = torch.as_tensor(obs, dtype=torch.float64), torch.as_tensor(next_obs, dtype=torch.float64)
        x = gp_inputs(obs_t, torch.as_tensor(action, dtype=torch.float64), tuple(self.task.angles))[None]
        y = (next_t - obs_t)[None]
        gp = self.gp
        if isinstance(gp, SparseGP):
            inputs, targets = gp.data
            self.gp = SparseGP(torch.cat([inputs, x]), torch.cat([targets, y]), gp.inputs, gp.params)
        else:
            self.gp = ExactGP(torch.cat([gp.inputs, x]), torch.cat([gp.targets, y]), gp.params)

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.gp is None:
            raise RuntimeError("GP-MPC acts on a fitted GP: call update() after the model's fit")
        if self.previous is not None:
            self.observe(*self.previous, obs)
        cfg, gp = self.cfg, self.gp
        start = torch.as_tensor(obs, dtype=torch.float64)
        started = time.perf_counter()
        with torch.enable_grad():
            result = solve_plan(lambda actions: plan_terms(start, actions, gp, self.task, cfg.variant, cfg.delta,
                                                           cfg.constrained),
                                self.plan, self.lower, self.upper, cfg.iterations, cfg.tolerance)
        self.episode["solve_s"] += time.perf_counter() - started
        self.episode["steps"] += 1
        self.episode["iterations"] += result.iterations
        self.episode["failures"] += result.failed
        self.episode["iteration_limits"] += result.iteration_limit
        self.failures_total += result.failed
        self.plan = np.concatenate([result.actions[1:], result.actions[-1:]])  # the warm start of the next step
        action = result.actions[0].copy()
        self.previous = (np.asarray(obs, dtype=np.float64), action)
        return action

    def episode_report(self, observed: np.ndarray) -> tuple[dict[str, float], dict[str, Any]]:
        """After a trial: the solver's failures (SLSQP broke down or ended infeasible, and the
        best point seen was applied), the steps that used up the iterations, the mean
        iterations and seconds per step."""
        steps = max(self.episode["steps"], 1)
        return {"gp_mpc/solver_failures": float(self.episode["failures"]),
                "gp_mpc/solver_failures_total": float(self.failures_total),
                "gp_mpc/iteration_limits": float(self.episode["iteration_limits"]),
                "gp_mpc/iterations_mean": self.episode["iterations"] / steps,
                "gp_mpc/solve_s_per_step": self.episode["solve_s"] / steps}, {}

    def state_dict(self) -> dict[str, Any]:
        """Between trials only the failure count outlives an episode (the plan and the GP's
        in-trial points are reset with it)."""
        return {"failures_total": self.failures_total}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.failures_total = int(state["failures_total"])
