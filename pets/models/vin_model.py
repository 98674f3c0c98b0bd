"""A variational integrator network as a PETS dynamics model (``model.type=VIN_PE`` / ``VIN_P``).

The observation must be generalised positions and their velocities (the task declares which
entries are which, ``pets.tasks.Task.positions`` / ``velocities``; angles among the positions
come from ``Task.angles``). Each member is a forced, damped ``VerletVIN`` stepped over the env's
control period ``h``, with a Gaussian head: the mean of the state change ``next_obs - obs`` is
the integrator's, its log-variance a soft-bounded MLP of the state and action, so the
propagation modes of PETS run on it unchanged.

Fitting is ``EnsembleModel``'s (bootstrap, holdout, early stopping, elites): ``VINNetwork``
presents the VIN behind the interface of ``GaussianEnsemble``. Unlike the MLP it takes raw
observations (the physics needs their units) and standardises only what its MLPs see, with the
same fitted input normaliser; its targets are always standardised, so that position and
velocity changes weigh alike and the log-variance bounds mean what they mean for the MLP.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor, nn

from pets.config import ModelConfig
from pets.models.ensemble import EnsembleModel, Normalizer
from pets.models.gaussian_mlp import GaussianEnsemble, ensemble_loss, soft_bounded_logvar
from pets.models.vin import VerletVIN


class VINNetwork(nn.Module):
    """VIN members with ``GaussianEnsemble``'s interface: raw ``[obs, action]`` in, the
    standardised state change (mean, log-variance) out."""

    def __init__(self, cfg: ModelConfig, obs_dim: int, act_dim: int, positions: tuple[int, ...],
                 velocities: tuple[int, ...], angles: tuple[int, ...], h: float,
                 input_normalizer: Normalizer, target_normalizer: Normalizer):
        super().__init__()
        self.members, self.out_dim, self.probabilistic = cfg.members, obs_dim, cfg.probabilistic
        self.obs_dim = obs_dim
        self.positions, self.velocities = list(positions), list(velocities)
        # Output order [q_next - q, v_next - v] back to the observation's order.
        self.register_buffer("observation_order", torch.argsort(torch.tensor(self.positions + self.velocities)),
                             persistent=False)
        self.angle_columns = [i for i in positions if i in angles]
        position_angles = tuple(j for j, i in enumerate(positions) if i in angles)
        self.linear_positions = [i for i in positions if i not in angles]
        # Shared with the model (and in its state dict twice): the MLPs standardise with its statistics.
        self.input_normalizer, self.target_normalizer = input_normalizer, target_normalizer
        self.dynamics = VerletVIN(cfg.members, len(positions), h, act_dim, position_angles, damped=True,
                                  state_dependent_input=True, hidden_size=cfg.hidden_size,
                                  num_layers=cfg.num_layers, activation=cfg.activation,
                                  standardise=self._standardise_positions, mass=cfg.vin_mass,
                                  substeps=cfg.vin_substeps, max_step=cfg.vin_max_step,
                                  max_substeps=cfg.vin_max_substeps)
        # The log-variance head sees angles as sin and cos only: a raw angle is not periodic, and
        # where it is not wrapped (Pendulum-v1's) it would extrapolate as the pole turns over.
        self.head_columns = [i for i in range(obs_dim + act_dim) if i not in self.angle_columns]
        head_in = len(self.head_columns) + 2 * len(self.angle_columns)
        self.logvar_head = GaussianEnsemble(cfg.members, head_in, obs_dim, cfg.hidden_size, cfg.num_layers,
                                            cfg.activation, probabilistic=False,
                                            learn_logvar_bounds=False) if cfg.probabilistic else None
        self.max_logvar = nn.Parameter(torch.full((1, 1, obs_dim), cfg.init_max_logvar),
                                       requires_grad=cfg.learn_logvar_bounds)
        self.min_logvar = nn.Parameter(torch.full((1, 1, obs_dim), cfg.init_min_logvar),
                                       requires_grad=cfg.learn_logvar_bounds)

    def _standardise_positions(self, linear: Tensor) -> Tensor:
        """The non-angle positions ``[..., k]`` in the units the normaliser fitted."""
        index = self.linear_positions
        return (linear - self.input_normalizer.mean[index]) / self.input_normalizer.std[index]

    def forward(self, x: Tensor, members: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """x ``[B, N, obs + act]`` raw -> standardised mean, logvar of ``next_obs - obs`` ``[B, N, obs]``."""
        obs, action = x[..., :self.obs_dim], x[..., self.obs_dim:]
        q, v = obs[..., self.positions], obs[..., self.velocities]
        q_next, v_next = self.dynamics(q, v, action, members)
        delta = torch.cat([q_next - q, v_next - v], dim=-1)[..., self.observation_order]
        mean = (delta - self.target_normalizer.mean) / self.target_normalizer.std
        if self.logvar_head is None:
            return mean, None
        angle = obs[..., self.angle_columns]
        features = torch.cat([self.input_normalizer(x)[..., self.head_columns], torch.sin(angle), torch.cos(angle)],
                             dim=-1)
        raw_logvar = self.logvar_head(features, members)[0]
        return mean, soft_bounded_logvar(raw_logvar, self.min_logvar, self.max_logvar)

    def loss(self, x: Tensor, target: Tensor, logvar_bound_coef: float = 0.01) -> Tensor:
        """As ``GaussianEnsemble.loss``: x ``[B, N, obs + act]``, target ``[B, N, obs]`` standardised."""
        mean, logvar = self(x)
        return ensemble_loss(mean, logvar, target, self.min_logvar, self.max_logvar, logvar_bound_coef)

    def weight_parameters(self) -> list[nn.Parameter]:
        """The MLPs' matmul weights (weight decay); a constant mass, the damping and the constant
        input map are not decayed."""
        networks = [self.dynamics.potential.network, self.logvar_head]
        if self.dynamics.input_map is not None:
            networks.append(self.dynamics.input_map.network)
        if self.dynamics.mass is not None:
            networks.append(self.dynamics.mass.network)
        return [w for network in networks if network is not None for w in network.weight_parameters()]


class VINPlanningNetwork:
    """The elite VIN members for the planner: raw ``[obs, action]`` ``[members, N, in]`` in,
    mean and log-variance of ``next_obs - obs`` in its own units out. It runs in fp32 whatever
    the planning precision (the integrator's small differences do not survive bf16)."""

    def __init__(self, model: VINModel):
        self.model, self.obs_dim = model, model.obs_dim
        self.members, self.probabilistic, self.out_dim = len(model.elites), model.cfg.probabilistic, model.obs_dim

    def __call__(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        return self.model.predict_delta(x[..., :self.obs_dim], x[..., self.obs_dim:], self.model.elites)


class VINModel(EnsembleModel):
    """An ensemble of VINs fitted like the Gaussian-MLP ensemble (``EnsembleModel.fit``)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: ModelConfig, positions: tuple[int, ...],
                 velocities: tuple[int, ...], angles: tuple[int, ...], h: float, holdout_salt: int = 0):
        cfg = dataclasses.replace(cfg, normalize_targets=True)  # see the module docstring
        super().__init__(obs_dim, act_dim, cfg, holdout_salt=holdout_salt)
        self.h = h
        self.ensemble = VINNetwork(cfg, obs_dim, act_dim, positions, velocities, angles, h,
                                   self.input_normalizer, self.target_normalizer)

    def inputs(self, obs: Tensor, action: Tensor) -> Tensor:
        """Raw ``[obs, action]``: the VIN standardises inside, where its MLPs need it."""
        return self.inputs_raw(obs, action)

    def planning_network(self, dtype: torch.dtype = torch.float32) -> VINPlanningNetwork:
        return VINPlanningNetwork(self)
