"""Sampling-based trajectory optimisers, written as pure functions over an objective.

``objective(candidates [pop, horizon, act_dim]) -> values [pop]`` (higher is better).
``cem_plan`` and ``icem_plan`` give them the one call of ``Optimizer``, by which
``pets.planning`` names them for the config.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import torch
from torch import Tensor

if TYPE_CHECKING:
    from pets.config import PlannerConfig

Objective = Callable[[Tensor], Tensor]


class CEMResult(NamedTuple):
    solution: Tensor
    """Mean of the final iteration's elites ``[horizon, act_dim]``."""
    best: Tensor
    """Best single candidate seen in the final iteration ``[horizon, act_dim]``."""
    best_value: float


@torch.no_grad()
def cem_optimize(objective: Objective, mean: Tensor, std: Tensor, lower: Tensor, upper: Tensor,
                 *, population: int, elites: int, iterations: int, momentum: float,
                 generator: torch.Generator, min_std: float = 0.0) -> CEMResult:
    """Cross-entropy method over bounded action sequences.

    mean, std ``[horizon, act_dim]``: the initial sampling distribution; lower, upper
    ``[act_dim]``: action bounds. Samples are drawn from a normal truncated at two standard
    deviations, whose spread is shrunk near a bound so that no sample leaves ``[lower,
    upper]`` (as Chua et al.). Each iteration refits mean and std to the ``elites`` best
    samples, keeping ``momentum`` of the old values. Stops early once every sampling std is
    below ``min_std`` (the distribution has collapsed; more iterations would not move it).
    """
    mean, std = mean.clone(), std.clone()
    for _ in range(iterations):
        room = torch.minimum(mean - lower, upper - mean).clamp_min(0.0)
        sample_std = torch.minimum(std, room / 2)
        noise = torch.randn((population, *mean.shape), generator=generator, device=mean.device)
        candidates = mean + sample_std * noise.clamp_(-2.0, 2.0)
        values = torch.nan_to_num(objective(candidates), nan=-torch.inf)
        elite_values, elite_index = torch.topk(values, elites)
        elite = candidates[elite_index]
        elite_mean = elite.mean(0)
        mean = momentum * mean + (1 - momentum) * elite_mean
        std = momentum * std + (1 - momentum) * elite.std(0, unbiased=False)
        if min_std > 0 and std.max().item() < min_std:
            break
    return CEMResult(elite_mean, elite[0], elite_values[0].item())


class ICEMResult(NamedTuple):
    solution: Tensor
    """What to execute ``[horizon, act_dim]``: the best candidate seen, or the elite mean."""
    best: Tensor
    best_value: float
    elites: Tensor
    """The final iteration's elites ``[elites, horizon, act_dim]``, best first (for warm starts)."""


def colored_noise(beta: float, shape: tuple[int, int, int], generator: torch.Generator,
                  device: torch.device | str = "cpu") -> Tensor:
    """Unit-variance Gaussian noise ``[n, horizon, act_dim]`` with power spectrum ~ 1 / f^beta
    along the horizon (beta = 0: white; beta = 2: smooth, "red" noise)."""
    n, horizon, act_dim = shape
    if beta == 0 or horizon < 2:
        return torch.randn(shape, generator=generator, device=device)
    freqs = torch.fft.rfftfreq(horizon, device=device)
    freqs[0] = freqs[1]  # the constant component gets the lowest frequency's weight
    scale = freqs ** (-beta / 2)
    real = torch.randn((n, act_dim, len(freqs)), generator=generator, device=device)
    imag = torch.randn((n, act_dim, len(freqs)), generator=generator, device=device)
    imag[..., 0] = 0  # the constant term is real
    if horizon % 2 == 0:
        imag[..., -1] = 0  # so is the Nyquist term
    signal = torch.fft.irfft(torch.complex(real * scale, imag * scale), n=horizon)
    # x_t = (X_0 + 2 sum_k Re(X_k e^{i w_k t}) + X_nyquist (-1)^t) / N: the real-only end terms
    # add variance s^2 each, every other term 4 s^2.
    weights = torch.full_like(scale, 4.0)
    weights[0] = 1.0
    if horizon % 2 == 0:
        weights[-1] = 1.0
    std = torch.sqrt((weights * scale**2).sum()) / horizon
    return (signal / std).transpose(1, 2)


@torch.no_grad()
def icem_optimize(objective: Objective, mean: Tensor, std: Tensor, lower: Tensor, upper: Tensor,
                  *, population: int, elites: int, iterations: int, momentum: float,
                  noise_beta: float, population_decay: float, keep_elites: float,
                  generator: torch.Generator, previous_elites: Tensor | None = None,
                  execute_best: bool = True, min_std: float = 0.0) -> ICEMResult:
    """Improved CEM (Pinneri et al., 2020): CEM with temporally correlated (colored) noise,
    a population that shrinks by ``population_decay`` each iteration, a ``keep_elites``
    fraction of elites carried into the next iteration (and, via ``previous_elites``, into the
    next control step), the mean itself evaluated in the last iteration, and the best
    sequence seen executed. Samples are clipped to the bounds. Stops early once every
    sampling std is below ``min_std``.

    mean, std ``[horizon, act_dim]``; previous_elites ``[k, horizon, act_dim]`` or None.
    """
    mean, std = mean.clone(), std.clone()
    kept = previous_elites
    best, best_value = mean, -torch.inf
    n_keep = int(round(keep_elites * elites))
    for i in range(iterations):
        n = max(int(population * population_decay ** -i), 2 * elites)
        noise = colored_noise(noise_beta, (n, *mean.shape), generator, mean.device)
        candidates = torch.clamp(mean + std * noise, lower, upper)
        extra = [] if kept is None or n_keep == 0 else [kept[:n_keep]]
        if i == iterations - 1:
            extra.append(mean.unsqueeze(0))
        if extra:
            candidates = torch.cat([candidates, *extra])
        values = torch.nan_to_num(objective(candidates), nan=-torch.inf)
        elite_values, elite_index = torch.topk(values, min(elites, len(candidates)))
        elite = candidates[elite_index]
        if elite_values[0].item() > best_value:
            best, best_value = elite[0], elite_values[0].item()
        mean = momentum * mean + (1 - momentum) * elite.mean(0)
        std = momentum * std + (1 - momentum) * elite.std(0, unbiased=False)
        kept = elite
        if min_std > 0 and std.max().item() < min_std:
            break
    return ICEMResult(best if execute_best else elite.mean(0), best, best_value, elite)


# --- the one call every optimiser gives the agent ---------------------------------------
class Plan(NamedTuple):
    solution: Tensor
    """The action sequence to execute from now ``[horizon, act_dim]``."""
    warm: Tensor | None
    """Sequences ``[k, horizon, act_dim]`` the optimiser wants back at the next step, shifted by
    one step (iCEM's elites); None for optimisers that keep nothing but the mean."""


Optimizer = Callable[..., Plan]
"""``(objective, mean, std, lower, upper, *, cfg: PlannerConfig, generator, warm) -> Plan``:
mean, std ``[horizon, act_dim]`` the sampling distribution warm-started from the last step's
plan, lower / upper ``[act_dim]`` the action bounds, ``warm`` the last step's ``Plan.warm``
(shifted). Each optimiser reads its own keys from ``cfg`` (and from its section, cfg.<name>)."""


def cem_plan(objective: Objective, mean: Tensor, std: Tensor, lower: Tensor, upper: Tensor, *, cfg: PlannerConfig,
         generator: torch.Generator, warm: Tensor | None) -> Plan:
    result = cem_optimize(objective, mean, std, lower, upper, population=cfg.population, elites=cfg.elites,
                          iterations=cfg.iterations, momentum=cfg.momentum, generator=generator,
                          min_std=cfg.min_std)
    return Plan(result.solution, None)


def icem_plan(objective: Objective, mean: Tensor, std: Tensor, lower: Tensor, upper: Tensor, *, cfg: PlannerConfig,
          generator: torch.Generator, warm: Tensor | None) -> Plan:
    icem = cfg.icem
    result = icem_optimize(objective, mean, std, lower, upper, population=cfg.population, elites=cfg.elites,
                           iterations=cfg.iterations, momentum=cfg.momentum, noise_beta=icem.noise_beta,
                           population_decay=icem.population_decay, keep_elites=icem.keep_elites,
                           generator=generator, previous_elites=warm, execute_best=icem.execute_best,
                           min_std=cfg.min_std)
    return Plan(result.solution, result.elites)
