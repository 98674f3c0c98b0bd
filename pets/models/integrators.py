"""The variational integrators that VINs step (``pets.models.vin``; Saemundsson, Terenin, Hofmann &
Deisenroth, AISTATS 2020), with forcing and dissipation for control (after Havens & Chowdhary,
L4DC 2021).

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

The functions are pure: the learned parts (``pets.models.vin``) come in as callables.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

GradientFn = Callable[[Tensor], Tensor]
"""q ``[..., dof]`` -> a generalised force or potential gradient ``[..., dof]``."""
MassFn = Callable[[Tensor], Tensor]
"""q ``[..., dof]`` -> a mass matrix ``[..., dof, dof]``."""


def apply_symmetric(matrix: Tensor, force: Tensor) -> Tensor:
    """``matrix [..., dof, dof]`` (symmetric) times each row of ``force [..., N, dof]``."""
    return force @ matrix


def conservative_and_applied(grad_potential: GradientFn, applied_force: GradientFn | None) -> GradientFn:
    """``q -> -grad U(q) + B(q) a``: every force of a step but the damping."""
    def force(position: Tensor) -> Tensor:
        total = -grad_potential(position)
        return total if applied_force is None else total + applied_force(position)
    return force


def newtonian_step(q: Tensor, q_prev: Tensor, grad_potential_q: Tensor, inverse_mass: Tensor, h: float) -> Tensor:
    """``q_{k+1} = 2 q_k - q_{k-1} - h^2 M^-1 grad U(q_k)``; all ``[..., N, dof]``, ``M^-1 [..., dof, dof]``."""
    return 2 * q - q_prev - h**2 * apply_symmetric(inverse_mass, grad_potential_q)


def verlet_step(q: Tensor, v: Tensor, h: float | Tensor, grad_potential: GradientFn, inverse_mass: Tensor,
                applied_force: GradientFn | None = None, damping: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """One forced, damped velocity-Verlet step (the module docstring derives it).

    q, v ``[..., N, dof]`` (m or rad, per second); ``inverse_mass [..., dof, dof]`` symmetric
    positive definite; ``applied_force(q)`` the generalised force of the held action
    (``B(q) a``); ``damping [..., 1, dof]`` the non-negative diagonal of ``D``. ``h`` is one step
    for all, or one per state (``[..., N, 1]``, as adaptive stepping takes them).
    """
    force = conservative_and_applied(grad_potential, applied_force)
    start = force(q) if damping is None else force(q) - damping * v
    v_half = v + 0.5 * h * apply_symmetric(inverse_mass, start)
    q_next = q + h * v_half
    v_next = v_half + 0.5 * h * apply_symmetric(inverse_mass, force(q_next))
    if damping is not None:
        # (I + h/2 M^-1 D): scaling column j of M^-1 by D_j is M^-1 D.
        eye = torch.eye(q.shape[-1], dtype=q.dtype, device=q.device)
        if isinstance(h, Tensor):  # a step per state: a system per state, [..., N, dof, dof]
            system = eye + 0.5 * h.unsqueeze(-1) * (inverse_mass * damping).unsqueeze(-3)
            return q_next, torch.linalg.solve(system, v_next.unsqueeze(-1)).squeeze(-1)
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
    Differentiable (``create_graph``) only while grad is enabled, as ``pets.models.vin.scalar_gradient``."""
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


def configuration_mass_step(q: Tensor, v: Tensor, h: float | Tensor, grad_potential: GradientFn, mass: MassFn,
                            applied_force: GradientFn | None = None, damping: Tensor | None = None,
                            iterations: int = 2) -> tuple[Tensor, Tensor]:
    """One forced, damped variational step of ``L = 1/2 q_dot^T M(q) q_dot - U(q)`` with a
    configuration-dependent mass ``M(q)`` (``mass(q) [..., N, dof, dof]``, symmetric positive
    definite), where ``verlet_step`` needs a constant one. Shapes (and ``h``) as ``verlet_step``'s.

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
    force = conservative_and_applied(grad_potential, applied_force)
    start_force = force(q) if damping is None else force(q) - damping * v
    mass_start, kinetic_start = mass_with_kinetic_gradient(mass, q)
    momentum = _times(mass_start, v) + 0.5 * h * start_force
    w = _solve(mass_start, momentum)
    for _ in range(iterations):  # a fixed, small count (2): no data-dependent Python loop
        mean_mass = 0.5 * (mass_start + mass(q + h * w))
        w = _solve(mean_mass, momentum + 0.25 * h * kinetic_start(w))
    q_next = q + h * w
    mass_next, kinetic_next = mass_with_kinetic_gradient(mass, q_next)
    end = _times(0.5 * (mass_start + mass_next), w) + 0.25 * h * kinetic_next(w) + 0.5 * h * force(q_next)
    h_matrix = h.unsqueeze(-1) if isinstance(h, Tensor) else h  # [..., N, 1, 1] against D's [..., 1, dof, dof]
    system = mass_next if damping is None else mass_next + 0.5 * h_matrix * torch.diag_embed(damping)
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
