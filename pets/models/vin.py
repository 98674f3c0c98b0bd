"""Variational integrator networks (Saemundsson, Terenin, Hofmann & Deisenroth, AISTATS 2020),
with forcing and dissipation for control (after Havens & Chowdhary, L4DC 2021): the learned parts.

A VIN does not learn the step ``x -> x_next`` freely: it learns a potential energy ``U(q)``
(an MLP), a constant mass (or a configuration-dependent one, ``M(q)``) and, for control, an
input map and a damping, and steps them with a variational integrator
(``pets.models.integrators``, which derives the steps).

Every network is an ensemble with weights ``[members, in, out]`` (``GaussianEnsemble``); tensors
are ``[members, N, ...]``. Gradients of ``U`` come from autograd, with a graph (so that they
train) only where gradients are being recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from pets.models.gaussian_mlp import GaussianEnsemble
from pets.models.integrators import configuration_mass_step, newtonian_step, verlet_step

MASSES = ("constant", "configuration")
"""The VIN's mass: a learned constant, or a learned function of the configuration ``M(q)``."""


def scalar_gradient(function: Callable[[Tensor], Tensor], x: Tensor) -> Tensor:
    """Gradient ``[..., d]`` of ``function(x).sum()`` at ``x [..., d]`` by autograd, also under
    ``no_grad`` (planning); itself differentiable (``create_graph``) only while grad is enabled,
    so that a loss on it trains ``function``'s parameters."""
    train = torch.is_grad_enabled()
    with torch.enable_grad():
        if not x.requires_grad:
            x = x.detach().requires_grad_(True)
        (gradient,) = torch.autograd.grad(function(x).sum(), x, create_graph=train)
    return gradient if train else gradient.detach()


def position_features(q: Tensor, angles: tuple[int, ...], standardise: Callable[[Tensor], Tensor] | None = None
                      ) -> Tensor:
    """q ``[..., dof]`` -> ``[standardised non-angle positions, sin, cos of the angles]``: a
    potential on these features is periodic in every angle."""
    others = [i for i in range(q.shape[-1]) if i not in angles]
    linear = q[..., others]
    if standardise is not None:
        linear = standardise(linear)
    angle = q[..., list(angles)]
    return torch.cat([linear, torch.sin(angle), torch.cos(angle)], dim=-1)


class Potential(nn.Module):
    """A learned potential energy ``U(q)`` per member: an MLP on ``position_features(q)``.

    ``standardise`` maps the non-angle positions to unit scale for the MLP (the model passes its
    fitted normaliser); the activation must be smooth, as training differentiates ``grad U``.
    """

    def __init__(self, members: int, dof: int, angles: tuple[int, ...] = (), hidden_size: int = 64,
                 num_layers: int = 2, activation: str = "tanh",
                 standardise: Callable[[Tensor], Tensor] | None = None):
        super().__init__()
        if activation == "relu":
            raise ValueError("a VIN's potential needs a smooth activation (its gradient is trained), not relu")
        self.angles, self.standardise = tuple(angles), standardise
        features = dof + len(self.angles)
        self.network = GaussianEnsemble(members, features, 1, hidden_size, num_layers, activation,
                                        probabilistic=False, learn_logvar_bounds=False)

    def forward(self, q: Tensor, members: Tensor | None = None) -> Tensor:
        """q ``[B, N, dof]`` -> U ``[B, N]``."""
        return self.network(position_features(q, self.angles, self.standardise), members)[0][..., 0]

    def gradient(self, q: Tensor, members: Tensor | None = None) -> Tensor:
        """grad U ``[B, N, dof]`` (``scalar_gradient``)."""
        return scalar_gradient(lambda position: self(position, members), q)


class InverseMass(nn.Module):
    """A constant ``M^-1 = L L^T`` per member, ``L`` lower triangular with a softplus diagonal:
    symmetric positive definite for any parameters. Starts at the identity."""

    def __init__(self, members: int, dof: int):
        super().__init__()
        self.raw = nn.Parameter(torch.zeros(members, dof, dof))
        with torch.no_grad():
            self.raw.diagonal(dim1=-2, dim2=-1).fill_(math.log(math.e - 1))  # softplus^-1(1)

    def forward(self, members: Tensor | None = None) -> Tensor:
        """``[B, dof, dof]``."""
        raw = self.raw if members is None else self.raw[members]
        factor = torch.tril(raw, -1) + torch.diag_embed(F.softplus(raw.diagonal(dim1=-2, dim2=-1)))
        return factor @ factor.transpose(-1, -2)


class MassMatrix(nn.Module):
    """A configuration-dependent mass ``M(q) = L(q) L(q)^T`` per member: ``L`` lower triangular,
    a learned constant plus an MLP on ``position_features(q)``, with a softplus diagonal, so
    symmetric positive definite for any parameters and periodic in every angle, plus ``floor I``
    (an MLP extrapolating far from the data drove ``L L^T`` singular in fp32 planning). The MLP's
    output layer starts at zero, so ``M`` starts at ``(1 + floor) I``."""

    floor = 1e-3

    def __init__(self, members: int, dof: int, angles: tuple[int, ...] = (), hidden_size: int = 64,
                 num_layers: int = 2, activation: str = "tanh",
                 standardise: Callable[[Tensor], Tensor] | None = None):
        super().__init__()
        self.dof, self.angles, self.standardise = dof, tuple(angles), standardise
        rows, columns = torch.tril_indices(dof, dof)
        self.register_buffer("rows", rows, persistent=False)
        self.register_buffer("columns", columns, persistent=False)
        self.constant = nn.Parameter(torch.zeros(members, 1, len(rows)))
        with torch.no_grad():
            self.constant[..., rows == columns] = math.log(math.e - 1)  # softplus^-1(1)
        self.network = GaussianEnsemble(members, dof + len(self.angles), len(rows), hidden_size, num_layers,
                                        activation, probabilistic=False, learn_logvar_bounds=False)
        with torch.no_grad():
            self.network.head.weight.zero_()

    def forward(self, q: Tensor, members: Tensor | None = None) -> Tensor:
        """q ``[B, N, dof]`` -> ``M(q) [B, N, dof, dof]``."""
        constant = self.constant if members is None else self.constant[members]
        entries = constant + self.network(position_features(q, self.angles, self.standardise), members)[0]
        factor = entries.new_zeros(*entries.shape[:-1], self.dof, self.dof)
        factor[..., self.rows, self.columns] = entries
        factor = torch.tril(factor, -1) + torch.diag_embed(F.softplus(factor.diagonal(dim1=-2, dim2=-1)))
        eye = torch.eye(self.dof, dtype=factor.dtype, device=factor.device)
        return factor @ factor.transpose(-1, -2) + self.floor * eye


class InputMap(nn.Module):
    """Generalised forces of an action: ``B a`` with a learned constant ``B`` ``[members, act, dof]``,
    or, if ``state_dependent``, ``B(q) a`` with ``B(q)`` an MLP on ``position_features(q)``."""

    def __init__(self, members: int, dof: int, act_dim: int, angles: tuple[int, ...] = (),
                 state_dependent: bool = False, hidden_size: int = 64, num_layers: int = 2,
                 activation: str = "tanh", standardise: Callable[[Tensor], Tensor] | None = None):
        super().__init__()
        self.dof, self.act_dim, self.angles, self.standardise = dof, act_dim, tuple(angles), standardise
        self.constant = nn.Parameter(torch.zeros(members, act_dim, dof))
        self.network = GaussianEnsemble(members, dof + len(self.angles), act_dim * dof, hidden_size, num_layers,
                                        activation, probabilistic=False,
                                        learn_logvar_bounds=False) if state_dependent else None

    def forward(self, q: Tensor, action: Tensor, members: Tensor | None = None) -> Tensor:
        """q ``[B, N, dof]``, action ``[B, N, act]`` -> force ``[B, N, dof]``."""
        constant = self.constant if members is None else self.constant[members]
        force = action @ constant
        if self.network is not None:
            matrix = self.network(position_features(q, self.angles, self.standardise), members)[0]
            force = force + (action.unsqueeze(-2) @ matrix.unflatten(-1, (self.act_dim, self.dof))).squeeze(-2)
        return force


class NewtonianVIN(nn.Module):
    """The Newtonian VIN: ``(q_{k-1}, q_k) -> q_{k+1}`` with a learned potential and mass."""

    def __init__(self, members: int, dof: int, h: float, angles: tuple[int, ...] = (), hidden_size: int = 64,
                 num_layers: int = 2, activation: str = "tanh"):
        super().__init__()
        self.h = h
        self.potential = Potential(members, dof, angles, hidden_size, num_layers, activation)
        self.inverse_mass = InverseMass(members, dof)

    def forward(self, q_prev: Tensor, q: Tensor) -> Tensor:
        """``[B, N, dof]`` each -> ``q_next [B, N, dof]``."""
        return newtonian_step(q, q_prev, self.potential.gradient(q), self.inverse_mass(), self.h)


class VerletVIN(nn.Module):
    """The velocity-Verlet VIN on ``(q, q_dot)``, optionally forced (``act_dim > 0``) and damped;
    ``mass="configuration"`` learns ``M(q)`` and steps by ``configuration_mass_step``. One call
    advances ``h`` seconds in ``substeps`` integrator steps of ``h / substeps``, the action held.

    ``max_step`` (position units per step: rad, m) makes the steps adaptive, per state: each
    step is at most ``h / substeps`` long and short enough that no position moves more than
    ``max_step`` at the step's starting velocity, but no shorter than ``h / max_substeps``. A
    fixed step of a fast state (a double pendulum's outer link whips past 40 rad/s) is too long
    for the implicit step's fixed point to contract, and its rollout runs away to infinity;
    adaptive steps spend the extra steps on those states only: a call makes as many passes as
    its fastest state needs, each over the columns ``N`` with time left."""

    def __init__(self, members: int, dof: int, h: float, act_dim: int = 0, angles: tuple[int, ...] = (),
                 damped: bool = False, state_dependent_input: bool = False, hidden_size: int = 64,
                 num_layers: int = 2, activation: str = "tanh",
                 standardise: Callable[[Tensor], Tensor] | None = None, mass: str = "constant",
                 substeps: int = 1, max_step: float | None = None, max_substeps: int = 32):
        super().__init__()
        if mass not in MASSES:
            raise ValueError(f"mass must be one of {MASSES}, got {mass!r}")
        if substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {substeps}")
        if max_step is not None and not max_step > 0:
            raise ValueError(f"max_step must be positive (or None: fixed steps), got {max_step}")
        if max_step is not None and max_substeps < substeps:
            raise ValueError(f"max_substeps ({max_substeps}) must be at least substeps ({substeps})")
        self.h, self.substeps, self.max_step, self.max_substeps = h, substeps, max_step, max_substeps
        self.potential = Potential(members, dof, angles, hidden_size, num_layers, activation, standardise)
        # A constant mass steps by velocity Verlet (explicit); M(q) by configuration_mass_step.
        self.inverse_mass = InverseMass(members, dof) if mass == "constant" else None
        self.mass = MassMatrix(members, dof, angles, hidden_size, num_layers, activation,
                               standardise) if mass == "configuration" else None
        self.input_map = InputMap(members, dof, act_dim, angles, state_dependent_input, hidden_size, num_layers,
                                  activation, standardise) if act_dim else None
        # softplus(-3) = 0.05: a little damping to start, free to go to zero.
        self.raw_damping = nn.Parameter(torch.full((members, 1, dof), -3.0)) if damped else None

    def damping(self, members: Tensor | None = None) -> Tensor | None:
        """The diagonal of ``D`` ``[B, 1, dof]`` (non-negative), or None if undamped."""
        if self.raw_damping is None:
            return None
        return F.softplus(self.raw_damping if members is None else self.raw_damping[members])

    def forward(self, q: Tensor, v: Tensor, action: Tensor | None = None, members: Tensor | None = None
                ) -> tuple[Tensor, Tensor]:
        """q, v ``[B, N, dof]``, action ``[B, N, act]`` -> ``q_next, v_next [B, N, dof]``."""
        damping = self.damping(members)
        inverse_mass = None if self.mass is not None else self.inverse_mass(members)

        def grad_potential(position: Tensor) -> Tensor:
            return self.potential.gradient(position, members)

        def step(q: Tensor, v: Tensor, h: float | Tensor, action: Tensor | None) -> tuple[Tensor, Tensor]:
            applied = None
            if self.input_map is not None and action is not None:
                def applied(position: Tensor) -> Tensor:
                    return self.input_map(position, action, members)
            if self.mass is not None:
                return configuration_mass_step(q, v, h, grad_potential, lambda position: self.mass(position, members),
                                               applied, damping)
            return verlet_step(q, v, h, grad_potential, inverse_mass, applied, damping)

        if self.max_step is None:
            for _ in range(self.substeps):  # a fixed count from the config, like time in a rollout
                q, v = step(q, v, self.h / self.substeps, action)
            return q, v
        return self._adaptive(q, v, action, step)

    def _adaptive(self, q: Tensor, v: Tensor, action: Tensor | None, step: Callable) -> tuple[Tensor, Tensor]:
        """``forward`` in steps of each state's own length (the class docstring); at most
        ``max_substeps`` iterations, each over the states (columns ``N``) with time left."""
        if q.shape[-2] == 0:
            return q, v
        if action is not None:
            action = action.expand(*q.shape[:-1], action.shape[-1])
        longest, shortest = self.h / self.substeps, self.h / self.max_substeps
        # Time is kept in at least fp32 (bf16 planning would round the step count), seconds left per state.
        clock = torch.promote_types(q.dtype, torch.float32)
        remaining = torch.full((*q.shape[:-1], 1), self.h, dtype=clock, device=q.device)
        for iteration in range(self.max_substeps):
            # The length is chosen, not learned: from the velocity without its graph. The time left
            # is split into equal steps of at most that length (a relative margin absorbs the
            # clock's rounding), so the last one ends on h exactly.
            speed = v.detach().to(clock).abs().amax(-1, keepdim=True)
            bound = (self.max_step / speed).clamp(shortest, longest)
            length = remaining / torch.ceil(remaining / bound * (1 - 1e-4)).clamp_min(1)
            if iteration == self.max_substeps - 1:
                length = remaining
            # NaN (a state already non-finite) compares false: such a state stops where it is.
            live = (remaining > 0).reshape(-1, q.shape[-2]).any(0).nonzero().squeeze(-1)
            if live.numel() == 0:
                break
            q_live, v_live = q.index_select(-2, live), v.index_select(-2, live)
            h_live = length.index_select(-2, live).to(q.dtype)
            q_next, v_next = step(q_live, v_live, h_live,
                                  None if action is None else action.index_select(-2, live))
            moving = h_live > 0  # a state of another member in a live column, or a finished one
            q = q.index_copy(-2, live, torch.where(moving, q_next, q_live))
            v = v.index_copy(-2, live, torch.where(moving, v_next, v_live))
            remaining = remaining - length
        return q, v
