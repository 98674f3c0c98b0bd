"""Chance constraints for the sampling planners (after Kamthe & Deisenroth, 2018).

A candidate action sequence is feasible when the probability that it breaks a state
constraint somewhere in the horizon is at most ``delta``; the probability is estimated by
propagation as the fraction of the candidate's particles that violated
(``pets.planning.propagation.Outcome.violation``). The optimisers (CEM, iCEM, MPPI) see only
one score per candidate, so the order "every feasible candidate by return, then every
infeasible one by violation probability (ties by return)" is folded into that score: feasible
candidates keep their return, so an unconstrained problem plans exactly as before; infeasible
ones are placed far below the worst feasible return, one step per rank.
"""

from __future__ import annotations

import torch
from torch import Tensor

GAP = 1e4
"""How far below the batch's lowest return the best infeasible candidate is put, in units of
the batch's return range (+1). MPPI weights candidates by ``exp(score / temperature)``: an
infeasible candidate then weighs at most ``exp(-GAP * unit / temperature)`` of a feasible one,
nothing for any temperature in the task's return units. Small enough that float32 still
resolves one unit steps: ``GAP * 6e-8 < 1``."""


def feasibility_first_scores(returns: Tensor, violation: Tensor, delta: float) -> Tensor:
    """Scores ``[n]`` whose order is: feasible candidates (``violation <= delta``) by return,
    then infeasible ones by violation probability ascending, ties by return. Non-finite returns
    stay -inf (a diverged prediction ranks last either way).

    returns, violation ``[n]`` (violation in [0, 1]) -> ``[n]``.
    """
    finite = torch.isfinite(returns)
    feasible = violation <= delta
    if bool(feasible.all()):
        return returns
    finite_returns = returns[finite]
    if len(finite_returns):
        low = finite_returns.min()
        unit = finite_returns.max() - low + 1.0
    else:
        low, unit = returns.new_zeros(()), returns.new_ones(())
    # Lexicographic order (violation up, then return down) by two stable sorts, the minor key first.
    order = torch.argsort(-returns, stable=True)
    order = order[torch.argsort(violation[order], stable=True)]
    rank = torch.empty_like(order)
    rank[order] = torch.arange(len(order), device=order.device)
    # Feasible candidates have the lowest violations: they hold ranks 0 .. n_feasible - 1.
    infeasible_rank = (rank - feasible.sum()).to(returns.dtype)
    infeasible_scores = low - unit * (GAP + infeasible_rank)
    scores = torch.where(feasible, returns, infeasible_scores)
    return torch.where(finite, scores, -torch.inf)
