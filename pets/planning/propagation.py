"""Particle propagation through the learned model: the returns of candidate action sequences.

Modes (Chua et al., 2018, section 4):
- ``ts1``: every particle's ensemble member is redrawn at every step;
- ``ts_inf``: every particle keeps one member for the whole horizon;
- ``expectation``: no sampling; each state moves by the mean prediction of the members;
- ``ds`` (distribution sampling): every particle goes through every member and its next
  state is drawn from the members' equal-weight mixture of Gaussians;
- ``mm`` (moment matching): as ``ds``, then each candidate's particles are replaced by draws
  from the one diagonal Gaussian with their mean and variance (matched exactly: the fresh
  standard-normal draws are standardised over the particles first).

Particles of the trajectory-sampling modes are evaluated as a ``[members, rows_per_member]``
grid, so that one batched matmul per layer runs all of them. The loop over time does only
the model step: noise for the whole horizon is drawn in one call, and rewards and
terminations (and, where asked, constraint violations) are computed once, batched over the
whole trajectory, after the loop. For
``ts_inf`` the grid is drawn once per call, so the loop does no gather or scatter at all.

The model is seen only through its planning view (``pets.models.base.PlanningView``): the
distribution of its output for a batch of states and actions, and the step from an output to
the next state and the learned extras (a learned reward, then a termination flag done when
above 0.5, for tasks without those functions). The task gives rewards and terminations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor

from pets.models.base import PlanningView
from pets.tasks import Task


class Outcome(NamedTuple):
    returns: Tensor
    """Each candidate's mean return over its particles ``[pop]``."""
    violation_by_step: Tensor | None
    """Each candidate's fraction of particles that had broken a state constraint by each step
    ``[pop, horizon]`` (non-decreasing along the horizon); None where not asked for."""

    @property
    def violation(self) -> Tensor | None:
        """The fraction over the whole horizon ``[pop]`` (the empirical violation probability)."""
        return None if self.violation_by_step is None else self.violation_by_step[..., -1]


@torch.no_grad()
def rollout_outcomes(model: PlanningView, task: Task, obs: Tensor, actions: Tensor, *, mode: str,
                     particles: int, generator: torch.Generator, violations: bool = False) -> Outcome:
    """Mean return over particles of each candidate and, with ``violations``, the fraction of
    its particles that violated the task's constraints, over the horizon and up to each step
    (``Outcome``).

    obs ``[obs_dim]`` (the current state), actions ``[pop, horizon, act_dim]``. Rewards (and
    violations) after a predicted termination do not count. A non-finite return becomes -inf
    so that it ranks worst.
    """
    if mode not in PROPAGATIONS:
        raise ValueError(f"unknown propagation mode {mode!r}: one of {tuple(PROPAGATIONS)}")
    if violations and not task.constraints:
        raise ValueError(f"task {task.name!r} declares no constraints: there is no violation to count")
    outcome = PROPAGATIONS[mode](model, task, obs, actions, particles, generator, violations)
    return outcome._replace(returns=torch.nan_to_num(outcome.returns, nan=-torch.inf, posinf=-torch.inf))


def rollout_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor, *,
                    mode: str, particles: int, generator: torch.Generator) -> Tensor:
    """``rollout_outcomes``' returns ``[pop]`` alone."""
    return rollout_outcomes(model, task, obs, actions, mode=mode, particles=particles, generator=generator).returns


def trajectory_outcomes(task: Task, states: Tensor, actions: Tensor, learned: Tensor | None = None,
                        model: PlanningView | None = None, violations: bool = False
                        ) -> tuple[Tensor, Tensor | None]:
    """Undiscounted returns of whole trajectories, in one batched call of the task's functions,
    and with ``violations`` whether each had broken a constraint by each step (1.0) or not (0.0).

    states ``[horizon + 1, *batch, obs_dim]``, actions ``[horizon, *batch, act_dim]``, learned
    ``[horizon, *batch, k]`` (the model's extra outputs, if any) -> returns ``[*batch]`` and
    violations ``[*batch, horizon]`` (up to and including each step) or None. A step's reward
    counts if no earlier step terminated (the terminal step's own reward counts); each step
    after the termination counts ``task.reward_after_termination``. Violations are judged on
    the states reached (``states[1:]``: the current state is given), up to and including the
    terminal step.
    """
    extra = 0
    if model is not None and model.learned_reward:
        rewards, extra = learned[..., 0], 1
    else:
        rewards = task.reward_fn(states[:-1], actions, states[1:])
    done = None
    if task.termination_fn is not None:
        done = task.termination_fn(states[:-1], actions, states[1:])
    elif model is not None and model.learned_termination:
        done = learned[..., extra] > 0.5
    ended_before = None
    if done is not None:
        ended_before = torch.cumsum(done, dim=0) - done.long() > 0
        rewards = torch.where(ended_before, task.reward_after_termination, rewards)
    violated = None
    if violations:
        step_violated = task.violated(states[1:])
        if ended_before is not None:
            step_violated = step_violated & ~ended_before
        violated = (torch.cumsum(step_violated, dim=0) > 0).movedim(0, -1).to(rewards.dtype)
    return rewards.sum(0), violated


def _per_candidate(values: Tensor | None, pop: int, particles: int) -> Tensor | None:
    """Per-row values ``[>= pop * particles, *rest]`` (padding rows last) -> candidate means
    ``[pop, *rest]``."""
    return None if values is None else values[:pop * particles].view(pop, particles, *values.shape[1:]).mean(1)


def _grid_size(rows: int, members: int) -> int:
    """Rows per member; when ``rows`` does not divide evenly the last cells are padding."""
    return -(-rows // members)


def _sample(model: PlanningView, state: Tensor, action: Tensor,
            noise: Tensor | None) -> Tensor:
    """One sampled model output ``[..., out]``: state delta, then any learned extras."""
    mean, logvar = model.distribution(state, action)
    if noise is None:
        return mean
    return torch.addcmul(mean, torch.exp(0.5 * logvar), noise)


def _observation_noise(model: PlanningView, shape: tuple[int, ...], generator: torch.Generator,
                       device: torch.device) -> Tensor | None:
    """Standard normal noise for a whole horizon ``[horizon, members, N, out]`` at once."""
    if not model.probabilistic:
        return None
    return torch.randn(shape, generator=generator, device=device)


def _stack_extras(extras: list[Tensor]) -> Tensor | None:
    return torch.stack(extras) if extras and extras[0].shape[-1] else None


def _ts_inf_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor,
                    particles: int, generator: torch.Generator, violations: bool = False) -> Outcome:
    pop, horizon, act_dim = actions.shape
    members, rows, device = model.members, pop * particles, obs.device
    per_member = _grid_size(rows, members)
    # Flat row r is particle (r % particles) of candidate (r // particles); grid cell g holds
    # flat row assignment[g] for the whole horizon (rows >= pop * particles are padding).
    assignment = torch.randperm(members * per_member, generator=generator, device=device)
    candidate = assignment.clamp(max=rows - 1) // particles
    grid_actions = actions.transpose(0, 1)[:, candidate].view(horizon, members, per_member, act_dim)
    noise = _observation_noise(model, (horizon, members, per_member, model.out_dim), generator, device)
    states, extras = [obs.expand(members, per_member, -1)], []
    for t in range(horizon):
        out = _sample(model, states[-1], grid_actions[t], None if noise is None else noise[t])
        next_state, extra = model.advance(states[-1], out)
        states.append(next_state)
        extras.append(extra)
    outcome = trajectory_outcomes(task, torch.stack(states), grid_actions, _stack_extras(extras), model, violations)

    def flat(grid_values: Tensor | None) -> Tensor | None:
        if grid_values is None:
            return None
        rest = grid_values.shape[2:]
        values = torch.empty(members * per_member, *rest, dtype=grid_values.dtype, device=device)
        values[assignment] = grid_values.reshape(-1, *rest)
        return values
    return Outcome(*(_per_candidate(flat(v), pop, particles) for v in outcome))


def _ts1_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor,
                 particles: int, generator: torch.Generator, violations: bool = False) -> Outcome:
    pop, horizon, act_dim = actions.shape
    members, rows, device = model.members, pop * particles, obs.device
    per_member = _grid_size(rows, members)
    padded = members * per_member
    # States stay in the flat [pop * particles] order (plus padding rows, copies of the
    # last candidate); each step a fresh random permutation deals the rows out to the
    # members (gather in, scatter back).
    candidate = torch.arange(padded, device=device).clamp(max=rows - 1) // particles
    flat_actions = actions[candidate].transpose(0, 1)  # [horizon, padded, act]
    deals = torch.argsort(torch.rand(horizon, padded, generator=generator, device=device), dim=1)
    noise = _observation_noise(model, (horizon, members, per_member, model.out_dim), generator, device)
    states, extras = [obs.expand(padded, -1)], []
    for t in range(horizon):
        deal = deals[t]
        grid_state = states[-1][deal].view(members, per_member, -1)
        grid_action = flat_actions[t][deal].view(members, per_member, act_dim)
        grid_out = _sample(model, grid_state, grid_action, None if noise is None else noise[t])
        out = torch.empty(padded, model.out_dim, device=device)
        out[deal] = grid_out.view(padded, -1)
        next_state, extra = model.advance(states[-1], out)
        states.append(next_state)
        extras.append(extra)
    outcome = trajectory_outcomes(task, torch.stack(states), flat_actions, _stack_extras(extras), model, violations)
    return Outcome(*(_per_candidate(v, pop, particles) for v in outcome))


def _expectation_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor,
                         particles: int = 1, generator: torch.Generator | None = None,
                         violations: bool = False) -> Outcome:
    """Particles and generator are unused: nothing is sampled."""
    pop, horizon, _ = actions.shape
    every_member = model.members, pop, -1
    step_actions = actions.transpose(0, 1)  # [horizon, pop, act]
    states, extras = [obs.expand(pop, -1)], []
    for t in range(horizon):
        mean, _ = model.distribution(states[-1].expand(every_member), step_actions[t].expand(every_member))
        next_state, extra = model.advance(states[-1], mean.mean(0))
        states.append(next_state)
        extras.append(extra)
    return Outcome(*trajectory_outcomes(task, torch.stack(states), step_actions, _stack_extras(extras), model,
                                        violations))


def match_moments(particles: Tensor, generator: torch.Generator) -> Tensor:
    """``[pop, P, d]`` -> fresh ``[pop, P, d]`` from the diagonal Gaussian of each candidate's P
    particles, with exactly their per-dimension mean and (population) variance; P >= 2."""
    mean = particles.mean(1, keepdim=True)
    std = particles.std(1, keepdim=True, unbiased=False)
    z = torch.randn(particles.shape, generator=generator, device=particles.device)
    z = (z - z.mean(1, keepdim=True)) / z.std(1, keepdim=True, unbiased=False)
    return mean + std * z


def _mixture_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor, particles: int,
                     generator: torch.Generator, moment_matching: bool, violations: bool) -> Outcome:
    pop, horizon, act_dim = actions.shape
    members, rows, device = model.members, pop * particles, obs.device
    # Flat rows [pop * particles]; each step all members see all rows ([members, rows] in one
    # batched matmul) and each row takes the output of a member drawn for it, then adds that
    # member's noise: a draw from the mixture. Member draws and noise for the whole horizon
    # are drawn at once.
    step_actions = actions.repeat_interleave(particles, dim=0).transpose(0, 1)  # [horizon, rows, act]
    chosen = torch.randint(members, (horizon, 1, rows, 1), generator=generator, device=device)
    noise = _observation_noise(model, (horizon, rows, model.out_dim), generator, device)
    every_member = members, rows, -1
    states, extras = [obs.expand(rows, -1)], []
    for t in range(horizon):
        mean, logvar = model.distribution(states[-1].expand(every_member), step_actions[t].expand(every_member))
        index = chosen[t].expand(1, rows, mean.shape[-1])
        out = mean.gather(0, index)[0]
        if noise is not None:
            out = torch.addcmul(out, torch.exp(0.5 * logvar.gather(0, index)[0]), noise[t])
        next_state, extra = model.advance(states[-1], out)
        if moment_matching:
            next_state = match_moments(next_state.view(pop, particles, -1), generator).view(rows, -1)
        states.append(next_state)
        extras.append(extra)
    outcome = trajectory_outcomes(task, torch.stack(states), step_actions, _stack_extras(extras), model, violations)
    return Outcome(*(_per_candidate(v, pop, particles) for v in outcome))


def _distribution_sampling_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor, particles: int,
                                   generator: torch.Generator, violations: bool = False) -> Outcome:
    return _mixture_returns(model, task, obs, actions, particles, generator, False, violations)


def _moment_matching_returns(model: PlanningView, task: Task, obs: Tensor, actions: Tensor, particles: int,
                             generator: torch.Generator, violations: bool = False) -> Outcome:
    return _mixture_returns(model, task, obs, actions, particles, generator, True, violations)


Propagation = Callable[[PlanningView, Task, Tensor, Tensor, int, torch.Generator, bool], Outcome]
"""(model, task, obs [obs_dim], actions [pop, horizon, act], particles, generator, violations) ->
``Outcome``: each candidate's mean return over its particles [pop] and, if asked, its violation
probability [pop] and that probability up to each step [pop, horizon]."""

PROPAGATIONS: dict[str, Propagation] = {
    "ts_inf": _ts_inf_returns,
    "ts1": _ts1_returns,
    "expectation": _expectation_returns,
    "ds": _distribution_sampling_returns,
    "mm": _moment_matching_returns,
}
"""The propagation modes by name (``planner.propagation``)."""
