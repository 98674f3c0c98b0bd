"""Gradient refinement of sampled plans (after Bharadhwaj, Xie & Shkurti, "Model-predictive
control via cross-entropy and gradient-based optimization", L4DC 2020).

A sampling optimiser finds the basin of a good plan but resolves it only to its sampling
spread (iCEM's 60 candidates over 20 steps, on the PILCO cart-pole). A few steps of gradient
ascent on the plan's return, differentiated through the model, move it toward the nearby
optimum (on that task: a better plan under the model at most steps, docs/results.md, though
not more trials held upright). The return is that of the planner's own propagation with its
randomness held fixed (the same ensemble members and noise draws at every step, common random
numbers), so that the steps ascend one smooth function rather than chase fresh noise.

The refined plans are then scored beside the unrefined one (``pets.control.mpc``) on draws of
their own, common to all of them and independent of the refinement's: a refinement that gained
on its fixed draws alone has no edge there, and under a chance constraint one
that the gradient (which sees the return, not the constraint) pushed over it scores infeasible
on those draws, as any candidate would.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from pets.models.base import PlanningView
from pets.planning.propagation import PROPAGATIONS
from pets.tasks import Task

DifferentiableReturns = Callable[[Tensor], Tensor]
"""``sequences [k, horizon, act_dim] -> returns [k]``, differentiable in the sequences and
deterministic (the same value for the same sequences)."""


def refine_sequences(returns: DifferentiableReturns, sequences: Tensor, lower: Tensor, upper: Tensor, *,
                     steps: int, lr: float) -> Tensor:
    """``steps`` steps of Adam ascent on ``returns`` from each of ``sequences [k, horizon,
    act_dim]`` at once (their returns are summed: each sequence gets its own gradient), projected
    onto the action bounds ``lower, upper [act_dim]`` after every step -> ``[k, horizon,
    act_dim]``. ``lr`` is in units of half the action range (Adam's first steps move every
    action by about that much). A sequence whose return turns non-finite goes back to its last
    iterate with a finite return and stays there. Gradients are taken for the sequences alone
    (not for any parameter behind ``returns``)."""
    centre, half = (upper + lower) / 2, (upper - lower) / 2
    unit = ((sequences.detach() - centre) / half).clamp(-1.0, 1.0).requires_grad_(True)
    last_finite = unit.detach().clone()
    stopped = torch.zeros(len(unit), dtype=torch.bool, device=unit.device)
    optimizer = torch.optim.Adam([unit], lr=lr)
    with torch.enable_grad():
        for _ in range(steps):
            values = returns(centre + half * unit)
            stopped |= ~torch.isfinite(values)
            if stopped.all():
                break
            with torch.no_grad():
                last_finite[~stopped] = unit[~stopped]
            (gradient,) = torch.autograd.grad(-values[~stopped].sum(), unit)
            gradient = gradient.nan_to_num(nan=0.0, posinf=0.0, neginf=0.0)
            gradient[stopped] = 0.0
            unit.grad = gradient
            optimizer.step()
            with torch.no_grad():
                unit.clamp_(-1.0, 1.0)
                unit[stopped] = last_finite[stopped]
    return (centre + half * unit).detach()


def fixed_draw_returns(model: PlanningView, task: Task, obs: Tensor, *, mode: str, particles: int,
                       seed: int) -> DifferentiableReturns:
    """The mean return over ``particles`` particles of propagation ``mode`` from ``obs
    [obs_dim]``, as a differentiable function of the sequences, with the same random draws (the
    ensemble members dealt, the noise) at every call: those of a generator seeded ``seed``."""
    propagate = PROPAGATIONS[mode]

    def returns(sequences: Tensor) -> Tensor:
        draws = torch.Generator(obs.device).manual_seed(seed)
        return propagate(model, task, obs, sequences, particles, draws, False).returns
    return returns
