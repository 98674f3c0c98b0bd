"""Variational integrator networks (Saemundsson, Terenin, Hofmann & Deisenroth, AISTATS 2020),
with forcing and dissipation for control (after Havens & Chowdhary, L4DC 2021).

A VIN does not learn the step ``x -> x_next`` freely: it learns a potential energy ``U(q)``
(an MLP), a constant mass (or a configuration-dependent one, ``M(q)``: see
``configuration_mass_step``) and, for control, an input map and a damping, and steps them with a
variational integrator. With a constant mass and the discrete Lagrangian (step ``h`` seconds)

    L_d(q0, q1) = h [ 1/2 ((q1 - q0) / h)^T M ((q1 - q0) / h) - (U(q0) + U(q1)) / 2 ]

the discrete Euler-Lagrange equations ``D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) = 0`` give
the Newtonian (Stormer-Verlet) form on positions alone:

    q_{k+1} = 2 q_k - q_{k-1} - h^2 M^-1 grad U(q_k).

Forces enter by the discrete Lagrange-d'Alembert principle; with the trapezoidal rule the
interval ``[k, k+1]`` gets the discrete forces ``F^- = h/2 F_k`` and ``F^+ = h/2 F_{k+1}``, with
``F = B(q) a - D q_dot`` (the action ``a_k`` is held over the interval, ``D`` is diagonal and
non-negative). The forced Legendre transforms ``p_k = -D1 L_d - F^-`` and
``p_{k+1} = D2 L_d + F^+`` give, in velocities ``v = M^-1 p``, the velocity-Verlet form that a
state-space model needs (observations are ``(q, q_dot)``):

    v_half  = v_k + h/2 M^-1 (-grad U(q_k) + B(q_k) a_k - D v_k)
    q_{k+1} = q_k + h v_half
    (I + h/2 M^-1 D) v_{k+1} = v_half + h/2 M^-1 (-grad U(q_{k+1}) + B(q_{k+1}) a_k)

The damping at the step's end is implicit, but linear in ``v_{k+1}`` with a constant matrix:
one small solve, stable for any damping. Without forces this is exactly the Newtonian form (it
produces the same positions) and is symplectic: it conserves a modified energy close to the true
one for exponentially long times instead of drifting.

Angles (SO(2)): the potential sees ``sin`` and ``cos`` of an angle, so it is periodic, and the
state keeps the angle itself. "Stays on the circle" is meant as: adding ``h v_half`` to an
angle is the same as rotating its embedding ``(cos, sin)`` by that angle, which keeps the
embedding unit-norm exactly (``so2_verlet_step`` runs that form; the tests compare the two).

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

MASSES = ("constant", "configuration")
"""The VIN's mass: a learned constant, or a learned function of the configuration ``M(q)``."""
GradientFn = Callable[[Tensor], Tensor]
"""q ``[..., dof]`` -> a generalised force or potential gradient ``[..., dof]``."""
MassFn = Callable[[Tensor], Tensor]
"""q ``[..., dof]`` -> a mass matrix ``[..., dof, dof]``."""


# --- the integrators (pure) -------------------------------------------------------------------
def apply_symmetric(matrix: Tensor, force: Tensor) -> Tensor:
    """``matrix [..., dof, dof]`` (symmetric) times each row of ``force [..., N, dof]``."""
    return force @ matrix


def newtonian_step(q: Tensor, q_prev: Tensor, grad_potential_q: Tensor, inverse_mass: Tensor, h: float) -> Tensor:
    """``q_{k+1} = 2 q_k - q_{k-1} - h^2 M^-1 grad U(q_k)``; all ``[..., N, dof]``, ``M^-1 [..., dof, dof]``."""
    return 2 * q - q_prev - h**2 * apply_symmetric(inverse_mass, grad_potential_q)


def verlet_step(q: Tensor, v: Tensor, h: float, grad_potential: GradientFn, inverse_mass: Tensor,
                applied_force: GradientFn | None = None, damping: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """One forced, damped velocity-Verlet step (the module docstring derives it).

    q, v ``[..., N, dof]`` (m or rad, per second); ``inverse_mass [..., dof, dof]`` symmetric
    positive definite; ``applied_force(q)`` the generalised force of the held action
    (``B(q) a``); ``damping [..., 1, dof]`` the non-negative diagonal of ``D``.
    """
    def force(position: Tensor) -> Tensor:
        total = -grad_potential(position)
        return total if applied_force is None else total + applied_force(position)

    start = force(q) if damping is None else force(q) - damping * v
    v_half = v + 0.5 * h * apply_symmetric(inverse_mass, start)
    q_next = q + h * v_half
    v_next = v_half + 0.5 * h * apply_symmetric(inverse_mass, force(q_next))
    if damping is not None:
        # (I + h/2 M^-1 D): scaling column j of M^-1 by D_j is M^-1 D.
        eye = torch.eye(q.shape[-1], dtype=q.dtype, device=q.device)
        system = eye + 0.5 * h * inverse_mass * damping
        v_next = torch.linalg.solve(system, v_next.transpose(-1, -2)).transpose(-1, -2)
    return q_next, v_next


def _times(matrix: Tensor, vector: Tensor) -> Tensor:
    """``matrix [..., dof, dof]`` times ``vector [..., dof]``."""
    return (matrix @ vector.unsqueeze(-1)).squeeze(-1)


def _solve(matrix: Tensor, vector: Tensor) -> Tensor:
    """``matrix^-1 vector``, ``matrix [..., dof, dof]``, ``vector [..., dof]``. Where a matrix is
    singular (a learned mass far outside the data, in fp32) the result is NaN, which the planners
    score as the worst return, instead of an error that ends the run."""
    solution, info = torch.linalg.solve_ex(matrix, vector.unsqueeze(-1))
    solution = solution.squeeze(-1)
    return torch.where((info > 0).unsqueeze(-1), torch.full_like(solution, math.nan), solution)


def mass_with_kinetic_gradient(mass: MassFn, q: Tensor) -> tuple[Tensor, Callable[[Tensor], Tensor]]:
    """``M(q) [..., dof, dof]`` and the function ``w -> d/dq (w^T M(q) w)`` at this ``q`` (``w``
    held fixed), both from one evaluation of ``M`` whose graph is kept for the gradients.
    Differentiable (``create_graph``) only while grad is enabled, as ``scalar_gradient``."""
    train = torch.is_grad_enabled()
    with torch.enable_grad():
        point = q if q.requires_grad else q.detach().requires_grad_(True)
        matrix = mass(point)

    def kinetic_gradient(w: Tensor) -> Tensor:
        # A vector-Jacobian product of M with the cotangent w w^T: w enters as a constant, not
        # traced (in training w itself depends on q through M, which d/dq (w^T M w) must not see).
        gradient = None
        if matrix.requires_grad:
            with torch.enable_grad():
                (gradient,) = torch.autograd.grad(matrix, point, grad_outputs=w.unsqueeze(-1) * w.unsqueeze(-2),
                                                  retain_graph=True, create_graph=train, allow_unused=True)
        if gradient is None:  # a mass that does not depend on q
            return torch.zeros_like(q)
        return gradient if train else gradient.detach()

    return (matrix if train else matrix.detach()), kinetic_gradient


def configuration_mass_step(q: Tensor, v: Tensor, h: float, grad_potential: GradientFn, mass: MassFn,
                            applied_force: GradientFn | None = None, damping: Tensor | None = None,
                            iterations: int = 2) -> tuple[Tensor, Tensor]:
    """One forced, damped variational step of ``L = 1/2 q_dot^T M(q) q_dot - U(q)`` with a
    configuration-dependent mass ``M(q)`` (``mass(q) [..., N, dof, dof]``, symmetric positive
    definite), where ``verlet_step`` needs a constant one. Shapes as ``verlet_step``'s.

    The discrete Lagrangian takes the trapezoidal rule for the kinetic energy too (so the step is
    symmetric and of second order): with ``w = (q1 - q0) / h`` and ``Mbar = (M(q0) + M(q1)) / 2``,
    ``L_d = h [1/2 w^T Mbar w - (U(q0) + U(q1)) / 2]``. The forced Legendre transforms, with
    ``p = M(q) v`` and ``g_i = d/dq (w^T M(q) w)`` at ``q_i``, give

        Mbar w = M(q0) v0 + h/2 F0 + h/4 g_0                          (implicit in w)
        q1 = q0 + h w
        (M(q1) + h/2 D) v1 = Mbar w + h/4 g_1 + h/2 (-grad U(q1) + B(q1) a)

    with ``F0 = -grad U(q0) + B(q0) a - D v0``. The first line is solved by ``iterations``
    fixed-point steps from the constant-mass guess ``w = M(q0)^-1 (M(q0) v0 + h/2 F0)`` (the
    velocity-Verlet half step); its contraction is of order ``h |dM/dq| |w| / |M|``. Two steps
    keep the second order (measured: the error after 1 s falls 3.8x from h = 0.05 to 0.025 with
    two, 2.0x with one), and more change little. ``g`` carries
    the velocity-quadratic (centrifugal, Coriolis) forces that a constant mass cannot express. With
    a constant ``M`` (``g = 0``) the step is ``verlet_step``'s.
    """
    def conservative(position: Tensor) -> Tensor:
        total = -grad_potential(position)
        return total if applied_force is None else total + applied_force(position)

    start_force = conservative(q) if damping is None else conservative(q) - damping * v
    mass_start, kinetic_start = mass_with_kinetic_gradient(mass, q)
    momentum = _times(mass_start, v) + 0.5 * h * start_force
    w = _solve(mass_start, momentum)
    for _ in range(iterations):  # a fixed, small count (2): no data-dependent Python loop
        mean_mass = 0.5 * (mass_start + mass(q + h * w))
        w = _solve(mean_mass, momentum + 0.25 * h * kinetic_start(w))
    q_next = q + h * w
    mass_next, kinetic_next = mass_with_kinetic_gradient(mass, q_next)
    end = _times(0.5 * (mass_start + mass_next), w) + 0.25 * h * kinetic_next(w) + 0.5 * h * conservative(q_next)
    system = mass_next if damping is None else mass_next + 0.5 * h * torch.diag_embed(damping)  # D: [..., 1, dof, dof]
    return q_next, _solve(system, end)


def rotate(embedding: Tensor, angle: Tensor) -> Tensor:
    """Rotate ``(cos, sin)`` embeddings ``[..., 2]`` by ``angle [...]`` radians."""
    c, s = embedding[..., 0], embedding[..., 1]
    ca, sa = torch.cos(angle), torch.sin(angle)
    return torch.stack([c * ca - s * sa, s * ca + c * sa], dim=-1)


def so2_verlet_step(embedding: Tensor, v: Tensor, h: float, potential_gradient: GradientFn,
                    inverse_inertia: float | Tensor) -> tuple[Tensor, Tensor]:
    """Velocity Verlet on the circle: one rotational degree of freedom as a unit vector.

    embedding ``[..., 2]`` = ``(cos theta, sin theta)``, v ``[...]`` rad/s;
    ``potential_gradient(e)`` the Euclidean gradient of ``U`` at ``e`` ``[..., 2]``. The torque is
    ``-dU/dtheta = -grad U . (-sin, cos)`` (the circle's tangent) and the drift is a rotation.
    """
    def torque(e: Tensor) -> Tensor:
        tangent = torch.stack([-e[..., 1], e[..., 0]], dim=-1)
        return -(potential_gradient(e) * tangent).sum(-1)

    v_half = v + 0.5 * h * inverse_inertia * torque(embedding)
    embedding_next = rotate(embedding, h * v_half)
    return embedding_next, v_half + 0.5 * h * inverse_inertia * torque(embedding_next)


# --- the learned parts ------------------------------------------------------------------------
def scalar_gradient(function: Callable[[Tensor], Tensor], x: Tensor) -> Tensor:
    """Gradient ``[..., d]`` of ``function(x).sum()`` at ``x [..., d]`` by autograd, also under
    ``no_grad`` (planning); itself differentiable (``create_graph``) only while grad is enabled,
    so that a loss on it trains ``function``'s parameters. A function that does not depend on
    ``x`` (a constant) has gradient zero."""
    train = torch.is_grad_enabled()
    with torch.enable_grad():
        if not x.requires_grad:
            x = x.detach().requires_grad_(True)
        value = function(x).sum()
        if not value.requires_grad:
            return torch.zeros_like(x)
        (gradient,) = torch.autograd.grad(value, x, create_graph=train, allow_unused=True)
    if gradient is None:
        return torch.zeros_like(x)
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
    ``mass="configuration"`` learns ``M(q)`` and steps by ``configuration_mass_step``."""

    def __init__(self, members: int, dof: int, h: float, act_dim: int = 0, angles: tuple[int, ...] = (),
                 damped: bool = False, state_dependent_input: bool = False, hidden_size: int = 64,
                 num_layers: int = 2, activation: str = "tanh",
                 standardise: Callable[[Tensor], Tensor] | None = None, mass: str = "constant"):
        super().__init__()
        if mass not in MASSES:
            raise ValueError(f"mass must be one of {MASSES}, got {mass!r}")
        self.h = h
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
        applied = None
        if self.input_map is not None and action is not None:
            def applied(position: Tensor) -> Tensor:
                return self.input_map(position, action, members)
        def grad_potential(position: Tensor) -> Tensor:
            return self.potential.gradient(position, members)

        if self.mass is not None:
            return configuration_mass_step(q, v, self.h, grad_potential, lambda position: self.mass(position, members),
                                           applied, self.damping(members))
        return verlet_step(q, v, self.h, grad_potential, self.inverse_mass(members), applied, self.damping(members))
