"""Chance constraints for the sampling planners (after Kamthe & Deisenroth, 2018).

A candidate action sequence is feasible when the probability that it breaks a state
constraint somewhere in the horizon is at most ``delta``; the probability is estimated by
propagation as the fraction of the candidate's particles that violated
(``pets.planning.propagation.Outcome.violation``). The optimisers (CEM, iCEM, MPPI) see one
score per candidate, so the order "every feasible candidate by return, then every infeasible
one by how long it stays safe, then by violation probability, ties by return" is folded into
that score: feasible candidates keep their return, so a batch without violations plans exactly
as before; infeasible ones sit ``INFEASIBLE_OFFSET * (unsafe steps + violation)`` below their
(clipped) return. "Unsafe steps": the steps of the horizon at which the probability of having
broken the constraint so far is above ``delta``. When nothing is feasible (a model fitted on a
few transitions sees every plan cross), the planner thus takes the plan whose predicted
crossing comes latest: MPC replans at every step, and the near steps are the ones it executes.
So a plan sure to cross at step k + 1 ranks above one with a 6% chance of crossing at step k
(delta 0.05), by design. ``planner.infeasible_order=probability`` ranks the infeasible by the
whole horizon's probability alone.

Probabilities are fractions of particles, k / P; they are compared with ``delta`` with a margin
of ``FRACTION_TOLERANCE``, so that a fraction equal to ``delta`` in exact arithmetic (1 of 20 at
0.05) is within it whatever its float rounding (float32's 1/20 is 0.0500000007).

The scores are absolute, not relative to the batch, so that scores of different iterations
compare (iCEM keeps the best candidate seen over its iterations), and float64, so that the
offset does not swallow the returns' digits.
"""

from __future__ import annotations

import torch
from torch import Tensor

INFEASIBLE_OFFSET = 1e12
"""How far below its return an infeasible candidate is scored, per unit of (unsafe steps +
violation probability). MPPI weights candidates by ``exp(score / temperature)``: beside a feasible
candidate an infeasible one weighs ``exp(-1e12 / temperature)``, i.e. nothing."""
RETURN_BOUND = 1e8
"""Returns are clipped to +-this inside the infeasible scores: with an offset step of
``1e12 / particles`` per violating particle, the violation probability then decides the order
for up to 5000 particles, the return only among equal probabilities. float64 resolves the
return to ~4e-3 at the score's magnitude for horizons up to 30."""


FRACTION_TOLERANCE = 1e-6
"""Margin of the comparisons with ``delta``: fractions of up to 10^5 particles lie 10^-5 apart,
far more than float32's rounding of them (~1e-8), so the margin changes no count's side."""


def is_feasible(score: Tensor) -> Tensor:
    """Whether a score of ``feasibility_first_scores`` is a feasible candidate's."""
    return score > -INFEASIBLE_OFFSET / 2


def feasibility_first_scores(returns: Tensor, violation: Tensor, delta: float) -> Tensor:
    """Scores ``[n]`` (float64) in the order: feasible candidates (violation probability at most
    ``delta`` over the whole horizon) by return, then infeasible ones by their number of safe
    steps descending (the steps over which the probability stays within ``delta``: a candidate
    expected to break the constraint later ranks higher), then by violation probability
    ascending, ties by return. Non-finite returns stay -inf (a diverged prediction ranks last
    either way).

    returns ``[n]``; violation ``[n, horizon]``, each candidate's violation probability up to
    each step (non-decreasing), or ``[n]``, the whole horizon's alone (then infeasible
    candidates rank by that probability) -> ``[n]``.
    """
    returns = returns.double()
    by_step = violation.double()
    if by_step.dim() == 1:
        by_step = by_step[:, None]
    total = by_step[:, -1]
    feasible = total <= delta + FRACTION_TOLERANCE
    # Infeasible: 1 <= unsafe steps <= horizon, and the probability in (delta, 1] breaks ties.
    unsafe_steps = (by_step > delta + FRACTION_TOLERANCE).sum(1).double()
    penalty = INFEASIBLE_OFFSET * (unsafe_steps + total)
    # Clipped for both: a feasible candidate's return far below -RETURN_BOUND (a half-diverged
    # prediction) would otherwise read as infeasible (``is_feasible``).
    clipped = returns.clamp(-RETURN_BOUND, RETURN_BOUND)
    scores = torch.where(feasible, clipped, clipped - penalty)
    return torch.where(torch.isfinite(returns), scores, -torch.inf)
