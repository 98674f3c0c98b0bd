"""The model seam: what every dynamics model gives the rest of the toolkit.

A model is fitted on ``Transitions`` and hands the planner a ``PlanningView``: a frozen,
inference-only object that, for a batch of states and actions, gives the distribution of the
model's output and turns a (sampled) output into the next state and any learned extras. The
view owns the model's preprocessing (e.g. sin/cos of angles) and its output layout (which
observation entries are predicted as deltas, whether a reward or termination flag follows);
propagation (``pets.planning.propagation``) sees nothing else of the model, and the task contributes
only its reward and termination functions.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch
from torch import Tensor


class Transitions(NamedTuple):
    obs: np.ndarray  # [N, obs_dim]
    action: np.ndarray  # [N, act_dim]
    next_obs: np.ndarray  # [N, obs_dim]
    reward: np.ndarray | None = None  # [N]
    terminated: np.ndarray | None = None  # [N] bool


class PlanningView(Protocol):
    members: int
    """Independent predictors the particles are dealt to (ensemble members; 1 for one model)."""
    probabilistic: bool
    """Whether ``distribution`` gives a log-variance (else outputs are deterministic)."""
    out_dim: int
    learned_reward: bool
    """The extras of ``advance`` start with a learned reward."""
    learned_termination: bool
    """The extras then hold a learned termination flag (done when above 0.5)."""

    def distribution(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor | None]:
        """obs ``[members, N, obs_dim]``, action ``[members, N, act_dim]`` (raw, fp32) -> mean and
        log-variance (None if deterministic) of the output ``[members, N, out_dim]``; row block
        ``b`` goes through member ``b``."""
        ...

    def advance(self, obs: Tensor, out: Tensor) -> tuple[Tensor, Tensor]:
        """obs ``[..., obs_dim]``, an output ``[..., out_dim]`` -> next obs ``[..., obs_dim]`` and the
        learned extras ``[..., k]`` (k = learned_reward + learned_termination)."""
        ...


class DynamicsModel(Protocol):
    """Anything that fits transitions and gives a planning view. Its ``state_dict`` holds
    everything a checkpoint needs to rebuild it (weights, normalisers, chosen members)."""

    device: torch.device

    def fit(self, data: Transitions, generator: np.random.Generator,
            on_epoch: Callable[[], None] | None = None) -> list[dict[str, float]]:
        """Fit on all ``data``; one flat metrics dict per epoch (``model/...`` keys)."""
        ...

    def planning_view(self, dtype: torch.dtype = torch.float32) -> PlanningView: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> Any: ...
