"""MPPI: model predictive path integral control (Williams et al., "Information theoretic MPC for
model-based reinforcement learning", ICRA 2017), as an optimiser over an objective.

Each iteration perturbs the nominal action sequence with Gaussian noise, scores the
perturbed sequences, and moves the nominal sequence by the softmax-weighted average of the
perturbations, ``weights = softmax(returns / temperature)`` (the paper's
``exp(-(S - min S) / lambda)`` with ``S = -return``). As in the paper, the updated sequence is
then smoothed along the horizon with a Savitzky-Golay filter (a least-squares polynomial fit
in a sliding window). The paper's control-cost term ``lambda u^T Sigma^-1 eps`` is left out,
as in other model-based uses of MPPI: the task's reward already prices the actions.
Samples are clipped to the action bounds; the perturbation used in the update is the clipped
one, so the nominal sequence stays inside the bounds too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor
from torch.nn import functional as F

from pets.planning.cem import Objective, Plan

if TYPE_CHECKING:
    from pets.config import PlannerConfig


def savgol_coefficients(window: int, order: int) -> Tensor:
    """The Savitzky-Golay smoothing weights ``[window]``: the value at the window's centre of the
    least-squares polynomial of degree ``order`` through the window's points."""
    offsets = torch.arange(window, dtype=torch.float64) - window // 2
    vandermonde = offsets[:, None] ** torch.arange(order + 1, dtype=torch.float64)
    return torch.linalg.pinv(vandermonde)[0].float()


def savgol_smooth(sequence: Tensor, window: int, order: int) -> Tensor:
    """Smooth ``[horizon, act_dim]`` along the horizon; the ends are padded by repeating the
    first and last actions. A window of 1 (or longer than the horizon) leaves it unchanged."""
    horizon = sequence.shape[0]
    if window <= 1 or window > horizon:
        return sequence
    weights = savgol_coefficients(window, order).to(sequence)
    padded = F.pad(sequence.T.unsqueeze(0), (window // 2, window // 2), mode="replicate")  # [1, act, h + w - 1]
    return F.conv1d(padded.transpose(0, 1), weights.view(1, 1, -1))[:, 0].T


@torch.no_grad()
def mppi_optimize(objective: Objective, nominal: Tensor, lower: Tensor, upper: Tensor, *, population: int,
                  iterations: int, temperature: float, noise_std: Tensor, smoothing_window: int,
                  smoothing_order: int, generator: torch.Generator) -> Tensor:
    """nominal ``[horizon, act_dim]`` (the warm start), noise_std ``[act_dim]`` -> the updated
    nominal sequence ``[horizon, act_dim]``."""
    nominal = nominal.clone()
    for _ in range(iterations):
        noise = noise_std * torch.randn((population, *nominal.shape), generator=generator, device=nominal.device)
        candidates = torch.clamp(nominal + noise, lower, upper)
        returns = torch.nan_to_num(objective(candidates), nan=-torch.inf)
        if not torch.isfinite(returns.max()):
            continue  # every candidate diverged: keep the nominal sequence
        # The scores may be float64 (chance-constrained planning): the weights follow the actions.
        weights = torch.softmax(returns / temperature, dim=0).to(nominal.dtype)
        nominal = nominal + torch.einsum("p,pha->ha", weights, candidates - nominal)
        # The filter's weights are partly negative (order >= 2): it can overshoot the bounds.
        nominal = torch.clamp(savgol_smooth(nominal, smoothing_window, smoothing_order), lower, upper)
    return nominal


def mppi_plan(objective: Objective, mean: Tensor, std: Tensor, lower: Tensor, upper: Tensor, *,
              cfg: PlannerConfig, generator: torch.Generator, warm: Tensor | None) -> Plan:
    """The registry's call (``pets.planning.cem.Optimizer``): noise std ``cfg.mppi.noise_std`` times
    half the action range; ``std`` and ``warm`` are not used (MPPI keeps only its nominal sequence,
    which the agent warm-starts by shifting)."""
    m = cfg.mppi
    solution = mppi_optimize(objective, mean, lower, upper, population=cfg.population, iterations=cfg.iterations,
                             temperature=m.temperature, noise_std=m.noise_std * (upper - lower) / 2,
                             smoothing_window=m.smoothing_window, smoothing_order=m.smoothing_order,
                             generator=generator)
    return Plan(solution, None)
