"""PILCO's dynamics model behind the model seam: one exact GP per observation entry, inputs
``[non-angle obs, sin angles, cos angles, action]``, targets ``next_obs - obs`` (prior mean:
the current state), hyperparameters by the marginal likelihood at every fit (warm-started from
the last fit), float64.

Beyond ``model.gp_max_points`` transitions it becomes a sparse GP (FITC, ``pets.models.sparse_gp``)
with that many inducing inputs, fitted jointly with the hyperparameters (first placed on a
random subset of the data, then kept from fit to fit), or, with ``model.gp_sparse=false``, the
exact GP on a random subset. Its planning view lets the particle planners use it too: one
member, Gaussian outputs (posterior variance + noise).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor

from pets.config import ModelConfig
from pets.models.base import Transitions
from pets.models.gp import ExactGP, GPParameters, fit_hyperparameters
from pets.models.moments import trig_points
from pets.models.sparse_gp import SparseGP, fit_sparse_hyperparameters


def gp_input_index(state_dim: int, angles: tuple[int, ...], action_dim: int) -> list[int]:
    """The GP's input layout: where ``[non-angle state, sin, cos, action]`` sits in the joint
    vector ``[state, sin angles, cos angles, action]`` (the one definition, for points here and
    for Gaussians in ``pets.control.pilco``)."""
    k = len(angles)
    plain = [i for i in range(state_dim) if i not in angles]
    return plain + list(range(state_dim, state_dim + 2 * k + action_dim))


def gp_inputs(obs: Tensor, action: Tensor, angles: tuple[int, ...]) -> Tensor:
    """``[..., obs_dim]``, ``[..., act_dim]`` -> ``[..., obs_dim + len(angles) + act_dim]``."""
    joint = torch.cat([trig_points(obs, angles), action], dim=-1)
    return joint[..., gp_input_index(obs.shape[-1], angles, action.shape[-1])]


class GPView:
    """The GP as ``PlanningView``: one member; the output is the state difference."""

    members, probabilistic, learned_reward, learned_termination = 1, True, False, False

    def __init__(self, gp: ExactGP, angles: tuple[int, ...], dtype: torch.dtype):
        self.gp, self.angles, self.dtype = gp, angles, dtype
        self.out_dim = gp.targets.shape[1]
        self.noise_var = torch.exp(2 * gp.params.log_noise_std)

    def distribution(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        flat = gp_inputs(obs, action, self.angles).reshape(-1, obs.shape[-1] + len(self.angles) + action.shape[-1])
        mean, var = self.gp.predict(flat)
        logvar = torch.log((var + self.noise_var).clamp_min(1e-12))
        shape = (*obs.shape[:-1], self.out_dim)
        return mean.float().reshape(shape), logvar.float().reshape(shape)

    def advance(self, obs: Tensor, out: Tensor) -> tuple[Tensor, Tensor]:
        return obs + out, out[..., :0]


class GPDynamics:
    def __init__(self, obs_dim: int, act_dim: int, cfg: ModelConfig, angles: tuple[int, ...] = (), seed: int = 0):
        self.obs_dim, self.act_dim, self.cfg, self.angles = obs_dim, act_dim, cfg, tuple(angles)
        self.device = torch.device("cpu")  # float64 linear algebra on n <= a few hundred points
        self.gp: ExactGP | SparseGP | None = None
        self.params: GPParameters | None = None
        self.inducing: Tensor | None = None  # [m, D], once the data outgrow gp_max_points

    def to(self, device: torch.device) -> GPDynamics:
        return self  # the GP stays on the CPU (float64); planning tensors are moved by the view's caller

    def fit(self, data: Transitions, generator: np.random.Generator,
            on_epoch: Callable[[], None] | None = None) -> list[dict[str, float]]:
        obs = torch.as_tensor(data.obs, dtype=torch.float64)
        action = torch.as_tensor(data.action, dtype=torch.float64)
        inputs = gp_inputs(obs, action, self.angles)
        targets = torch.as_tensor(data.next_obs, dtype=torch.float64) - obs
        if not (torch.isfinite(inputs).all() and torch.isfinite(targets).all()):
            raise FloatingPointError("the GP's training data is non-finite (NaN or inf in the observations)")
        m = self.cfg.gp_max_points
        if len(inputs) > m and not self.cfg.gp_sparse:
            keep = np.sort(generator.choice(len(inputs), m, replace=False))
            inputs, targets = inputs[keep], targets[keep]
        if on_epoch is not None:
            on_epoch()
        if len(inputs) > m:
            if self.inducing is None:  # first placed on a random subset; then moved by each fit
                subset = torch.as_tensor(np.sort(generator.choice(len(inputs), m, replace=False)))
                self.inducing = inputs[subset]
                if self.params is None:  # a first fit beyond m points: start from the exact GP's on the subset
                    self.params, _ = fit_hyperparameters(inputs[subset], targets[subset], self.cfg.gp_iterations)
            self.params, self.inducing, nlml = fit_sparse_hyperparameters(
                inputs, targets, self.inducing, self.params, steps=self.cfg.gp_iterations)
            self.gp = SparseGP(inputs, targets, self.inducing, self.params)
        else:
            self.params, nlml = fit_hyperparameters(inputs, targets, steps=self.cfg.gp_iterations, init=self.params)
            self.gp = ExactGP(inputs, targets, self.params)
        return [{"model/gp_nlml": float(nlml.mean()), "model/gp_points": float(len(inputs)),
                 "model/gp_inducing": float(len(self.gp.inputs) if isinstance(self.gp, SparseGP) else 0),
                 "model/gp_jitter": self.gp.jitter,
                 "model/gp_noise_std_mean": float(torch.exp(self.params.log_noise_std).mean())}]

    def planning_view(self, dtype: torch.dtype = torch.float32) -> GPView:
        if self.gp is None:
            raise RuntimeError("the GP has not been fitted yet")
        return GPView(self.gp, self.angles, dtype)

    def state_dict(self) -> dict[str, Any]:
        if self.gp is None:
            return {}
        inputs, targets = self.gp.data if isinstance(self.gp, SparseGP) else (self.gp.inputs, self.gp.targets)
        state = {"inputs": inputs, "targets": targets, **self.params._asdict()}
        return state | ({"inducing": self.inducing} if isinstance(self.gp, SparseGP) else {})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state:
            self.params = GPParameters(state["log_lengthscales"], state["log_signal_std"], state["log_noise_std"])
            self.inducing = state.get("inducing")
            self.gp = (ExactGP(state["inputs"], state["targets"], self.params) if self.inducing is None
                       else SparseGP(state["inputs"], state["targets"], self.inducing, self.params))
