"""Variational integrator networks: the integrators' invariants on hand-made systems, the
learned parts' structure, and the VIN model behind the seam."""

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pets.config import ModelConfig, load_config
from pets.models import MODELS
from pets.models.base import Transitions
from pets.models.integrators import configuration_mass_step, newtonian_step, rotate, so2_verlet_step, verlet_step
from pets.models.vin import InverseMass, MassMatrix, Potential, VerletVIN
from pets.planning.propagation import rollout_returns
from pets.tasks import Task, UnsupportedTaskError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from forecast import rk4  # noqa: E402  (the benchmark's reference integrator, arrays or tensors)

H, OMEGA = 0.1, 2.0  # step (s) and natural frequency (rad/s) of the hand-made systems
STEPS = 10_000


def harmonic_gradient(q):
    return OMEGA**2 * q


def pendulum_gradient(q):
    return OMEGA**2 * torch.sin(q)


def pendulum_energy(q, v):
    return 0.5 * v**2 + OMEGA**2 * (1 - torch.cos(q))


def euler_energies(q, v, gradient, energy):
    energies = []
    for _ in range(STEPS):
        q, v = q + H * v, v - H * gradient(q)
        energies.append(energy(q, v))
    return torch.stack(energies)


def test_newtonian_step_conserves_the_harmonic_oscillators_discrete_energy_where_euler_drifts():
    # q_{k+1} = (2 - h^2 w^2) q_k - q_{k-1} keeps ((q_k - q_{k-1}) / h)^2 / 2 + w^2 q_k q_{k-1} / 2
    # exactly (the invariant of a two-term linear recurrence): no drift, only rounding.
    def discrete_energy(q, q_prev):
        return 0.5 * ((q - q_prev) / H) ** 2 + 0.5 * OMEGA**2 * q * q_prev

    q_start = torch.tensor([[1.0], [0.2]], dtype=torch.float64)
    q_prev, q = q_start, torch.tensor([[0.98], [0.5]], dtype=torch.float64)
    v_start = (q - q_prev) / H
    start = discrete_energy(q, q_prev)
    errors = []
    for _ in range(STEPS):
        q, q_prev = newtonian_step(q, q_prev, harmonic_gradient(q), torch.eye(1, dtype=torch.float64), H), q
        errors.append(((discrete_energy(q, q_prev) - start) / start).abs().max())
    assert max(errors) < 1e-11
    euler = euler_energies(q_start, v_start, harmonic_gradient, lambda q, v: 0.5 * v**2 + 0.5 * OMEGA**2 * q**2)
    assert (euler[-1] > 100 * euler[0]).all()  # Euler gains a factor 1 + h^2 w^2 every step


def test_verlet_conserves_the_harmonic_modified_energy_exactly():
    # Kick-drift-kick Verlet keeps v^2 / 2 + w^2 q^2 (1 - h^2 w^2 / 4) / 2 exactly.
    def modified(q, v):
        return 0.5 * v**2 + 0.5 * OMEGA**2 * q**2 * (1 - H**2 * OMEGA**2 / 4)

    def true(q, v):
        return 0.5 * v**2 + 0.5 * OMEGA**2 * q**2

    q = torch.tensor([[1.0], [-0.3]], dtype=torch.float64)
    v = torch.tensor([[0.0], [2.0]], dtype=torch.float64)
    start, true_start, worst, true_worst = modified(q, v), true(q, v), 0.0, 0.0
    for _ in range(STEPS):
        q, v = verlet_step(q, v, H, harmonic_gradient, torch.eye(1, dtype=torch.float64))
        worst = max(worst, ((modified(q, v) - start) / start).abs().max().item())
        true_worst = max(true_worst, ((true(q, v) - true_start) / true_start).abs().max().item())
    assert worst < 1e-11
    # ...and not the true energy: its error oscillates at O(h^2 w^2 / 4), which the check above would see.
    assert 1e-3 < true_worst < H**2 * OMEGA**2 / 2


def test_verlet_pendulum_energy_error_is_bounded_without_drift_and_matches_newtonian_positions():
    q0, v0 = torch.tensor([[1.5]], dtype=torch.float64), torch.tensor([[0.0]], dtype=torch.float64)
    q, v = q0, v0
    energies, positions = [], []
    for _ in range(STEPS):
        q, v = verlet_step(q, v, H, pendulum_gradient, torch.eye(1, dtype=torch.float64))
        energies.append(pendulum_energy(q, v))
        positions.append(q)
    start = pendulum_energy(q0, v0)
    error = ((torch.stack(energies) - start) / start).abs().flatten()
    # Bounded at O(h^2 w^2), and no drift: the first and the last thousand steps look alike.
    assert error.max() < 0.01
    assert error[-1000:].max() < 1.01 * error[:1000].max()
    assert abs(error[-5000:].mean() - error[:5000].mean()) < 0.02 * error[:5000].mean()
    euler = euler_energies(q0, v0, pendulum_gradient, pendulum_energy)
    assert ((euler[-1] - start) / start).abs() > 0.5  # Euler drifts far
    # Without forces the velocity form runs the same positions as the Newtonian form.
    q_prev, q = positions[0], positions[1]
    for k in range(2, 200):
        q, q_prev = newtonian_step(q, q_prev, pendulum_gradient(q), torch.eye(1, dtype=torch.float64), H), q
        torch.testing.assert_close(q, positions[k], rtol=0, atol=1e-12)


def test_so2_step_stays_on_the_circle_and_matches_the_angle_form():
    # U = -w^2 cos(theta) = -w^2 e_0 on the embedding: the Euclidean gradient is (-w^2, 0).
    def gradient(e):
        return torch.stack([torch.full_like(e[..., 0], -OMEGA**2), torch.zeros_like(e[..., 1])], dim=-1)

    theta = torch.tensor([0.3, 2.5, -3.0], dtype=torch.float64)
    embedding = torch.stack([torch.cos(theta), torch.sin(theta)], -1)
    v = torch.tensor([0.0, 1.0, -4.0], dtype=torch.float64)
    q, w = theta.view(3, 1), v.view(3, 1)
    for _ in range(STEPS):
        embedding, v = so2_verlet_step(embedding, v, H, gradient, 1.0)
        q, w = verlet_step(q, w, H, pendulum_gradient, torch.eye(1, dtype=torch.float64))
    torch.testing.assert_close(embedding.norm(dim=-1), torch.ones(3, dtype=torch.float64), rtol=0, atol=1e-12)
    torch.testing.assert_close(embedding, torch.cat([torch.cos(q), torch.sin(q)], -1), rtol=0, atol=1e-8)
    torch.testing.assert_close(v, w.flatten(), rtol=0, atol=1e-8)
    torch.testing.assert_close(rotate(embedding, torch.full((3,), 2 * math.pi, dtype=torch.float64)), embedding)


def test_potential_is_periodic_in_angles_and_its_gradient_matches_finite_differences():
    torch.manual_seed(0)
    potential = Potential(2, 2, angles=(1,), hidden_size=16).double()
    q = torch.randn(2, 5, 2, dtype=torch.float64)
    shifted = q + torch.tensor([0.0, 2 * math.pi], dtype=torch.float64)
    torch.testing.assert_close(potential(shifted), potential(q))
    assert not torch.allclose(potential(q + torch.tensor([0.5, 0.0], dtype=torch.float64)), potential(q))
    gradient = potential.gradient(q)
    eps = 1e-6
    for j in range(2):
        step = torch.zeros(2, dtype=torch.float64)
        step[j] = eps
        numeric = (potential(q + step) - potential(q - step)) / (2 * eps)
        torch.testing.assert_close(gradient[..., j], numeric, rtol=1e-6, atol=1e-8)


def test_inverse_mass_is_symmetric_positive_definite_and_starts_at_identity():
    mass = InverseMass(3, 2)
    torch.testing.assert_close(mass(), torch.eye(2).expand(3, 2, 2))
    with torch.no_grad():
        mass.raw.copy_(torch.randn(3, 2, 2, generator=torch.Generator().manual_seed(1)) * 3)
    matrix = mass()
    torch.testing.assert_close(matrix, matrix.transpose(-1, -2))
    assert (torch.linalg.eigvalsh(matrix) > 0).all()


def test_a_positive_force_accelerates_in_the_positive_direction_by_constant_acceleration_kinematics():
    inverse_mass = torch.tensor([[2.0, 0.5], [0.5, 1.0]], dtype=torch.float64)
    force = torch.tensor([3.0, -1.0], dtype=torch.float64)
    q, v = torch.tensor([[0.1, 0.2]], dtype=torch.float64), torch.tensor([[0.5, -0.5]], dtype=torch.float64)
    q1, v1 = verlet_step(q, v, H, torch.zeros_like, inverse_mass, applied_force=lambda position: force)
    acceleration = inverse_mass @ force
    torch.testing.assert_close(v1, v + H * acceleration)
    torch.testing.assert_close(q1, q + H * v + 0.5 * H**2 * acceleration)
    # Through the module: a positive action on a positive constant input map pushes positively.
    vin = VerletVIN(1, 1, H, act_dim=1)
    with torch.no_grad():
        vin.input_map.constant.fill_(2.0)
        for layer in vin.potential.network.hidden:
            layer.weight.zero_()
        vin.potential.network.head.weight.zero_()  # flat potential
    zero = torch.zeros(1, 1, 1)
    q_push, v_push = vin(zero, zero, torch.ones(1, 1, 1))
    q_pull, v_pull = vin(zero, zero, -torch.ones(1, 1, 1))
    assert q_push.item() > 0 and v_push.item() > 0 and q_pull.item() < 0 and v_pull.item() < 0
    torch.testing.assert_close(v_push, torch.full_like(v_push, H * 2.0))


@pytest.mark.parametrize("damping", [1e-3, 0.3, 10.0])
def test_damping_removes_the_modified_energy_monotonically(damping):
    def modified(q, v):
        return 0.5 * v**2 + 0.5 * OMEGA**2 * q**2 * (1 - H**2 * OMEGA**2 / 4)

    q = torch.tensor([[1.0], [0.0], [-0.4]], dtype=torch.float64)
    v = torch.tensor([[0.0], [1.0], [3.0]], dtype=torch.float64)
    d = torch.full((1, 1), damping, dtype=torch.float64)
    energy = modified(q, v)
    for step in range(500):
        q_next, v_next = verlet_step(q, v, H, harmonic_gradient, torch.eye(1, dtype=torch.float64), damping=d)
        if step == 0:  # the implicit end-of-step damping, solved by hand for one degree of freedom
            v_half = v + 0.5 * H * (-harmonic_gradient(q) - damping * v)
            expected = (v_half - 0.5 * H * harmonic_gradient(q + H * v_half)) / (1 + 0.5 * H * damping)
            torch.testing.assert_close(v_next, expected)
        q, v = q_next, v_next
        new_energy = modified(q, v)
        assert (new_energy < energy).all()
        energy = new_energy


# --- a configuration-dependent mass: a pendulum on a free cart --------------------------------
# q = (x, theta), theta = 0 hanging down, bob of mass MP at distance ELL: the cart-pole's mass
# matrix couples the two through cos(theta), and its equations carry the centrifugal force.
MC, MP, ELL, G = 1.0, 0.3, 0.6, 9.81


def cart_pendulum_mass(q):
    c = torch.cos(q[..., 1])
    top = torch.stack([torch.full_like(c, MC + MP), MP * ELL * c], -1)
    bottom = torch.stack([MP * ELL * c, torch.full_like(c, MP * ELL**2)], -1)
    return torch.stack([top, bottom], -2)


def cart_pendulum_gradient(q):
    return torch.stack([torch.zeros_like(q[..., 0]), MP * G * ELL * torch.sin(q[..., 1])], -1)


def cart_pendulum_energy(q, v):
    kinetic = 0.5 * (v * (cart_pendulum_mass(q) @ v.unsqueeze(-1)).squeeze(-1)).sum(-1)
    return kinetic - MP * G * ELL * torch.cos(q[..., 1])


def cart_pendulum_rate(q, v):
    """The equations of motion written out: M(q) q'' = (m l sin(theta) theta'^2, -m g l sin(theta))."""
    s = torch.sin(q[..., 1])
    rhs = torch.stack([MP * ELL * s * v[..., 1] ** 2, -MP * G * ELL * s], -1)
    return v, torch.linalg.solve(cart_pendulum_mass(q), rhs.unsqueeze(-1)).squeeze(-1)


def cart_pendulum_rk4(q, v, seconds, dt):
    def rate(state):
        return torch.cat(cart_pendulum_rate(state[..., :2], state[..., 2:]), -1)

    end = rk4(rate, torch.cat([q, v], -1), dt, round(seconds / dt))
    return end[..., :2], end[..., 2:]


CART_Q = torch.tensor([[0.0, 2.0], [0.3, -0.5]], dtype=torch.float64)
CART_V = torch.tensor([[0.5, 1.0], [-1.0, 3.0]], dtype=torch.float64)


def test_configuration_mass_step_solves_its_discrete_legendre_transforms():
    """Against the discrete Lagrangian written out and differentiated by autograd: the step's end
    point satisfies -D1 L_d - h/2 F0 = M(q0) v0 and D2 L_d + h/2 F1 = M(q1) v1, forced and damped."""
    def discrete_lagrangian(q0, q1):
        w = (q1 - q0) / H
        mean_mass = 0.5 * (cart_pendulum_mass(q0) + cart_pendulum_mass(q1))
        potential = -MP * G * ELL * (torch.cos(q0[..., 1]) + torch.cos(q1[..., 1])) / 2
        return (H * (0.5 * (w * (mean_mass @ w.unsqueeze(-1)).squeeze(-1)).sum(-1) - potential)).sum()

    push = torch.tensor([2.0, -0.5], dtype=torch.float64)
    damping = torch.tensor([[0.4, 0.1]], dtype=torch.float64)
    with torch.no_grad():
        q1, v1 = configuration_mass_step(CART_Q, CART_V, H, cart_pendulum_gradient, cart_pendulum_mass,
                                         applied_force=lambda q: push.expand_as(q), damping=damping, iterations=60)
    q0, q1 = CART_Q.clone().requires_grad_(True), q1.clone().requires_grad_(True)
    d1, d2 = torch.autograd.grad(discrete_lagrangian(q0, q1), (q0, q1))
    with torch.no_grad():
        start = (cart_pendulum_mass(CART_Q) @ CART_V.unsqueeze(-1)).squeeze(-1)
        end = (cart_pendulum_mass(q1) @ v1.unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(-d1 - 0.5 * H * (push - damping * CART_V), start, rtol=0, atol=1e-12)
    torch.testing.assert_close(d2 + 0.5 * H * (push - damping * v1), end, rtol=0, atol=1e-12)


def test_configuration_mass_step_is_the_same_function_in_training_and_in_planning():
    """With grad enabled (training; q also requiring grad, as in multi-step training) the step
    must compute what it computes under no_grad (planning), and stay differentiable."""
    push = torch.tensor([2.0, -0.5], dtype=torch.float64)
    damping = torch.tensor([[0.4, 0.1]], dtype=torch.float64)

    def step(q):
        return configuration_mass_step(q, CART_V, 0.1, cart_pendulum_gradient, cart_pendulum_mass,
                                       applied_force=lambda p: push.expand_as(p), damping=damping)

    with torch.no_grad():
        planned = step(CART_Q)
    for q in (CART_Q, CART_Q.clone().requires_grad_(True)):
        trained = step(q)
        for left, right in zip(trained, planned):
            torch.testing.assert_close(left.detach(), right, rtol=0, atol=1e-12)
    (gradient,) = torch.autograd.grad(sum(t.sum() for t in trained), q)
    assert torch.isfinite(gradient).all() and gradient.abs().sum() > 0
    # The learned mass through the module, its MLP made non-trivial.
    torch.manual_seed(0)
    vin = VerletVIN(2, 2, 0.1, act_dim=1, angles=(1,), damped=True, mass="configuration", hidden_size=16).double()
    with torch.no_grad():
        vin.mass.network.head.weight.normal_(0.0, 0.5)
    q, v, a = CART_Q.expand(2, -1, -1), CART_V.expand(2, -1, -1), torch.ones(2, 2, 1, dtype=torch.float64)
    with torch.no_grad():
        planned = vin(q, v, a)
    trained = vin(q, v, a)
    for left, right in zip(trained, planned):
        torch.testing.assert_close(left.detach(), right, rtol=0, atol=1e-12)
    trained[1].sum().backward()
    assert vin.mass.network.head.weight.grad.abs().sum() > 0


@torch.no_grad()  # as in planning: no graph grows over the 10k steps
def test_configuration_mass_step_converges_at_second_order_and_keeps_the_energy():
    # Against RK4 of the equations of motion (which carry the centrifugal term): halving the
    # step quarters the error after 1 s.
    truth = cart_pendulum_rk4(CART_Q, CART_V, 1.0, 1e-3)
    errors = []
    for h in (0.05, 0.025):
        q, v = CART_Q, CART_V
        for _ in range(round(1.0 / h)):
            q, v = configuration_mass_step(q, v, h, cart_pendulum_gradient, cart_pendulum_mass, iterations=20)
        errors.append(max((q - truth[0]).abs().max(), (v - truth[1]).abs().max()).item())
    assert errors[0] < 0.05 and 3.5 < errors[0] / errors[1] < 4.5, errors
    # A constant mass (frozen at the start) cannot follow the coupling: its error does not shrink.
    frozen = torch.linalg.inv(cart_pendulum_mass(CART_Q))
    q, v = CART_Q, CART_V
    for _ in range(40):
        q, v = verlet_step(q.unsqueeze(-2), v.unsqueeze(-2), 0.025, cart_pendulum_gradient, frozen)
        q, v = q.squeeze(-2), v.squeeze(-2)
    assert (q - truth[0]).abs().max() > 20 * errors[1]
    # Over 3000 steps of 0.05 s (150 s) the energy error stays bounded: it oscillates, it does not drift.
    q, v = CART_Q, CART_V
    start = cart_pendulum_energy(q, v)
    error = []
    for _ in range(3000):
        q, v = configuration_mass_step(q, v, 0.05, cart_pendulum_gradient, cart_pendulum_mass, iterations=4)
        error.append(((cart_pendulum_energy(q, v) - start) / start.abs()).abs())
    error = torch.stack(error)
    assert error.max() < 0.02, error.max()
    assert error[-1000:].max() < 1.5 * error[:1000].max()


def small_vin(mass: str, h: float, **steps) -> VerletVIN:
    """A forced, damped two-member VIN on the cart-pole's coordinates (fp64); ``steps``: its
    substeps, max_step, max_substeps."""
    return VerletVIN(2, 2, h, act_dim=1, angles=(1,), damped=True, mass=mass, hidden_size=16, **steps).double()


@torch.no_grad()
def perturb(model: VerletVIN) -> VerletVIN:
    """Move the parameters away from the initial identity mass and zero heads (seeded by the caller)."""
    for parameter in model.parameters():
        parameter.add_(0.3 * torch.randn_like(parameter))
    return model


@pytest.mark.parametrize("mass", ["constant", "configuration"])
@torch.no_grad()
def test_substeps_divide_the_control_period_and_converge(mass):
    torch.manual_seed(0)

    def vin(h: float, substeps: int) -> VerletVIN:
        return small_vin(mass, h, substeps=substeps)

    coarse = perturb(vin(0.1, 5))
    q, v = CART_Q.expand(2, -1, -1), CART_V.expand(2, -1, -1)
    a = torch.tensor([1.0, -0.5], dtype=torch.float64).view(1, 2, 1).expand(2, -1, -1)
    fine = vin(0.02, 1)
    fine.load_state_dict(coarse.state_dict())
    state = (q, v)
    for _ in range(5):  # five steps of 0.02 s by hand
        state = fine(*state, a)
    for left, right in zip(coarse(q, v, a), state):
        torch.testing.assert_close(left, right, rtol=0, atol=1e-12)
    reference = vin(0.1, 200)
    reference.load_state_dict(coarse.state_dict())
    one = vin(0.1, 1)
    one.load_state_dict(coarse.state_dict())
    exact = torch.cat(reference(q, v, a), -1)
    error_one = (torch.cat(one(q, v, a), -1) - exact).abs().max()
    error_five = (torch.cat(coarse(q, v, a), -1) - exact).abs().max()
    assert error_one > 1e-3  # the one-step prediction is measurably off at h = 0.1
    assert error_five < error_one / 10  # second order: about 25x smaller for 5x smaller steps


@pytest.mark.parametrize("mass", ["constant", "configuration"])
def test_adaptive_steps_refine_fast_states_only(mass):
    torch.manual_seed(0)

    def vin(**steps) -> VerletVIN:
        return small_vin(mass, 0.1, **steps)

    fixed = perturb(vin(substeps=2))
    adaptive, reference, huge = vin(substeps=2, max_step=0.05, max_substeps=64), vin(substeps=1000), \
        vin(substeps=2, max_step=1e9)
    for model in (adaptive, reference, huge):
        model.load_state_dict(fixed.state_dict())
    # Two slow states (|v| h / 2 below max_step: two steps, as fixed) and a fast one (|v| = 40).
    q = torch.tensor([[0.0, 2.0], [0.3, -0.5], [0.1, 1.0]], dtype=torch.float64).expand(2, -1, -1)
    v = torch.tensor([[0.5, 0.2], [-0.3, 0.4], [5.0, 40.0]], dtype=torch.float64).expand(2, -1, -1)
    a = torch.tensor([1.0, -0.5, 0.3], dtype=torch.float64).view(1, 3, 1).expand(2, -1, -1)
    with torch.no_grad():
        exact = torch.cat(reference(q, v, a), -1)
        coarse, refined = torch.cat(fixed(q, v, a), -1), torch.cat(adaptive(q, v, a), -1)
    torch.testing.assert_close(refined[:, :2], coarse[:, :2], rtol=0, atol=1e-12)  # the slow: untouched
    error_fixed, error_adaptive = (coarse[:, 2] - exact[:, 2]).abs().max(), (refined[:, 2] - exact[:, 2]).abs().max()
    assert torch.isfinite(refined).all()
    assert error_adaptive < error_fixed / 50, (error_adaptive, error_fixed)
    # A bound no state reaches is the fixed steps, gradients included (the length carries no graph).
    def output_and_gradients(model: VerletVIN) -> tuple[torch.Tensor, list[torch.Tensor]]:
        start = q.clone().requires_grad_(True)
        model.zero_grad()
        out = torch.cat(model(start, v, a), -1)
        out.square().sum().backward()
        return out.detach(), [start.grad, *(p.grad for p in model.parameters() if p.grad is not None)]

    (out_fixed, grads_fixed), (out_huge, grads_huge) = output_and_gradients(fixed), output_and_gradients(huge)
    torch.testing.assert_close(out_huge, out_fixed, rtol=0, atol=1e-12)
    assert len(grads_huge) == len(grads_fixed) > 1
    for left, right in zip(grads_huge, grads_fixed):
        torch.testing.assert_close(left, right, rtol=0, atol=1e-10)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_adaptive_step_lengths_per_state(dtype):
    """The lengths ``_adaptive`` hands its step: recorded with a constant-velocity step."""
    model = VerletVIN(2, 2, 0.1, substeps=4, max_step=0.05, max_substeps=32)
    lengths = []

    def drift(q, v, h, action):  # the action carries each column's index through the selection
        lengths.append((h, action[..., 0].long()))
        return q + h * v, v

    # Column 0: member 0 slow (4 steps of h/4), member 1 fast (the 32-step floor); column 1:
    # 2 rad/s in both (0.05 / 2 = h/4 exactly: 4 steps); column 2: 10 rad/s (h/20: 20 steps).
    v = torch.tensor([[[0.1, 0.0], [2.0, 0.0], [10.0, 0.0]],
                      [[100.0, 0.0], [-2.0, 1.0], [0.0, -10.0]]], dtype=dtype, requires_grad=True)
    q = torch.zeros(2, 3, 2, dtype=dtype)
    columns = torch.arange(3, dtype=dtype).view(1, 3, 1).expand(2, -1, -1)
    q_next, _ = model._adaptive(q, v, columns, drift)
    assert all(not h.requires_grad for h, _ in lengths)  # the length carries no graph
    assert len(lengths) == 32
    # Every state's lengths sum to h; each state moved exactly v h (constant velocity).
    torch.testing.assert_close(q_next, 0.1 * v.detach(), rtol=1e-5, atol=1e-6)
    per_state = torch.zeros(2, 3, dtype=torch.float64)
    counts = torch.zeros(2, 3, dtype=torch.long)
    for h, live in lengths:  # h [2, live, 1]: the live columns of that pass (0 for a finished state)
        per_state[:, live[0]] += h.squeeze(-1).double()
        counts[:, live[0]] += (h.squeeze(-1) > 0).long()
        assert (h <= 0.1 / 4 * (1 + 1e-4)).all()
        assert ((h == 0) | (h >= 0.1 / 32 * (1 - 1e-3))).all()  # no step under the floor, none doubled
    torch.testing.assert_close(per_state, torch.full((2, 3), 0.1, dtype=torch.float64), rtol=1e-5, atol=0)
    assert counts.tolist() == [[4, 4, 20], [32, 4, 20]]


def test_adaptive_steps_stop_a_nan_state_without_spreading_it():
    torch.manual_seed(0)
    model = VerletVIN(1, 2, 0.1, act_dim=1, mass="configuration", damped=True, hidden_size=8,
                      substeps=1, max_step=0.01, max_substeps=8).double()
    q = torch.tensor([[[0.0, 1.0], [0.2, 0.1]]], dtype=torch.float64)
    v = torch.tensor([[[math.nan, 1.0], [0.5, -0.5]]], dtype=torch.float64)
    with torch.no_grad():
        q_next, v_next = model(q, v, torch.zeros(1, 2, 1, dtype=torch.float64))
        alone = model(q[:, 1:], v[:, 1:], torch.zeros(1, 1, 1, dtype=torch.float64))
    assert torch.isfinite(q_next[0, 1]).all() and torch.isfinite(v_next[0, 1]).all()
    torch.testing.assert_close(q_next[:, 1:], alone[0], rtol=0, atol=1e-12)
    torch.testing.assert_close(v_next[:, 1:], alone[1], rtol=0, atol=1e-12)
    assert torch.isnan(v_next[0, 0]).any()


def test_configuration_mass_step_with_a_constant_mass_is_the_verlet_step():
    mass = torch.tensor([[2.0, 0.5], [0.5, 1.0]], dtype=torch.float64)
    push = torch.tensor([1.0, -2.0], dtype=torch.float64)
    damping = torch.tensor([[0.3, 0.7]], dtype=torch.float64)
    q, v = CART_Q.unsqueeze(0), CART_V.unsqueeze(0)  # [1, 2, dof]: one member, two states
    expected = verlet_step(q, v, H, cart_pendulum_gradient, torch.linalg.inv(mass), lambda p: push.expand_as(p),
                           damping.unsqueeze(0))
    got = configuration_mass_step(q, v, H, cart_pendulum_gradient, lambda p: mass.expand(*p.shape, 2),
                                  lambda p: push.expand_as(p), damping.unsqueeze(0), iterations=1)
    for left, right in zip(got, expected):
        torch.testing.assert_close(left, right, rtol=0, atol=1e-13)


def test_mass_matrix_is_symmetric_positive_definite_periodic_and_starts_at_identity():
    torch.manual_seed(0)
    mass = MassMatrix(3, 2, angles=(1,), hidden_size=16).double()
    q = torch.randn(3, 7, 2, dtype=torch.float64)
    torch.testing.assert_close(mass(q), (1 + mass.floor) * torch.eye(2, dtype=torch.float64).expand(3, 7, 2, 2))
    with torch.no_grad():
        mass.network.head.weight.normal_(0.0, 1.0)
        mass.constant.normal_(0.0, 2.0)
    matrix = mass(q)
    torch.testing.assert_close(matrix, matrix.transpose(-1, -2))
    assert (torch.linalg.eigvalsh(matrix) > mass.floor / 2).all()
    # Where L L^T loses rank (a diagonal entry of L at softplus(-200)), the floor keeps M invertible.
    collapsed = copy.deepcopy(mass)
    with torch.no_grad():
        collapsed.constant[..., -1] = -200.0
        collapsed.network.head.weight[..., -1] = 0.0
        collapsed.network.head.bias[..., -1] = 0.0
    smallest = torch.linalg.eigvalsh(collapsed(q)).min()
    assert collapsed.floor / 2 < smallest < 2 * collapsed.floor
    torch.testing.assert_close(mass(q + torch.tensor([0.0, 2 * math.pi], dtype=torch.float64)), matrix)
    assert not torch.allclose(mass(q + torch.tensor([0.0, 0.5], dtype=torch.float64)), matrix)


# --- the model behind the seam -----------------------------------------------------------------
PENDULUM_DT = 0.05


def damped_pendulum_data(n: int, seed: int) -> Transitions:
    """theta'' = -w^2 sin theta - 0.2 theta' + 2 a, RK4 with 20 substeps per control period."""
    rng = np.random.default_rng(seed)

    def rate(state, action):
        theta, omega = state[:, 0], state[:, 1]
        return np.stack([omega, -OMEGA**2 * np.sin(theta) - 0.2 * omega + 2.0 * action[:, 0]], 1)

    obs = np.column_stack([rng.uniform(-math.pi, math.pi, n), rng.uniform(-3, 3, n)])
    action = rng.uniform(-1, 1, (n, 1))
    return Transitions(obs, action, rk4(lambda state: rate(state, action), obs.copy(), PENDULUM_DT / 20, 20))


def pendulum_reward(obs, action, next_obs):
    return torch.cos(next_obs[..., 0])


PENDULUM_TASK = Task("damped_pendulum", "none", pendulum_reward, angles=(0,), positions=(0,), velocities=(1,))


@pytest.mark.parametrize("mass", ["constant", "configuration"])
def test_vin_model_fits_a_damped_pendulum_and_plans_through_the_propagation(mass):
    torch.manual_seed(0)
    cfg = ModelConfig(type="VIN_PE", ensemble_size=3, hidden_size=32, num_layers=2, max_epochs=25, patience=25,
                      lr=3e-3, vin_mass=mass)
    model = MODELS["VIN_PE"](2, 1, cfg, PENDULUM_TASK, 0, PENDULUM_DT)
    history = model.fit(damped_pendulum_data(600, seed=0), np.random.default_rng(0))
    test = damped_pendulum_data(200, seed=1)
    view = model.planning_view()
    obs = torch.as_tensor(test.obs, dtype=torch.float32).expand(view.members, -1, -1)
    action = torch.as_tensor(test.action, dtype=torch.float32).expand(view.members, -1, -1)
    mean, logvar = view.distribution(obs, action)
    assert mean.shape == logvar.shape == (3, 200, 2)
    next_obs, extras = view.advance(obs, mean)
    assert next_obs.shape == (3, 200, 2) and extras.shape == (3, 200, 0)
    # Unseen states: the velocity change is predicted to a small fraction of its spread.
    true_delta = torch.as_tensor(test.next_obs - test.obs, dtype=torch.float32)
    error = (mean - true_delta).pow(2).mean(dim=(0, 1)).sqrt()
    assert (error / true_delta.std(0) < 0.1).all(), error / true_delta.std(0)
    assert history[-1]["model/holdout_mse_best"] < 0.1 * history[0]["model/holdout_mse"]
    returns = rollout_returns(view, PENDULUM_TASK, torch.zeros(2), torch.zeros(50, 5, 1), mode="ts_inf",
                              particles=6, generator=torch.Generator().manual_seed(0))
    assert returns.shape == (50,) and torch.isfinite(returns).all()


@pytest.mark.parametrize("mass", ["constant", "configuration"])
def test_vin_state_dict_is_plain_tensors_and_round_trips(mass):
    torch.manual_seed(0)
    cfg = ModelConfig(type="VIN_P", hidden_size=8, num_layers=1, max_epochs=2, vin_mass=mass)
    model = MODELS["VIN_P"](2, 1, cfg, PENDULUM_TASK, 0, PENDULUM_DT)
    model.fit(damped_pendulum_data(100, seed=2), np.random.default_rng(0))
    state = model.state_dict()
    assert all(isinstance(value, torch.Tensor) for value in state.values())
    torch.manual_seed(1)
    fresh = MODELS["VIN_P"](2, 1, cfg, PENDULUM_TASK, 0, PENDULUM_DT)
    fresh.load_state_dict(state)
    obs, action = torch.randn(1, 9, 2), torch.randn(1, 9, 1)
    for left, right in zip(model.planning_view().distribution(obs, action),
                           fresh.planning_view().distribution(obs, action)):
        torch.testing.assert_close(left, right)


def test_a_task_without_positions_refuses_vin_at_build_time_in_one_line():
    from pets.build import build
    from pets.tasks import get_task

    cfg = load_config(None, ["task=inverted_pendulum", "model.type=VIN_PE", "video_every=0", "trials=1"])
    with pytest.raises(UnsupportedTaskError) as error:
        build(cfg, get_task("inverted_pendulum"), render=False)
    message = str(error.value)
    assert "'inverted_pendulum'" in message and "Task.positions" in message and "\n" not in message
    undeclared = Task("bare", "none", pendulum_reward)
    with pytest.raises(ValueError, match="declares none"):
        MODELS["VIN_PE"](2, 1, ModelConfig(type="VIN_PE"), undeclared, 0, PENDULUM_DT)
    with pytest.raises(ValueError, match="control period"):
        MODELS["VIN_PE"](2, 1, ModelConfig(type="VIN_PE"), PENDULUM_TASK, 0, None)


def test_cartpole_builds_a_vin_with_the_envs_control_period():
    from pets.build import build
    from pets.tasks import get_task

    cfg = load_config(None, ["model.type=VIN_PE", "video_every=0", "trials=1", "model.hidden_size=8"])
    parts = build(cfg, get_task("cartpole_swingup"), render=False)
    try:
        assert parts.model.h == pytest.approx(0.04)
        assert parts.model.ensemble.angle_columns == [1]
    finally:
        parts.env.close()


def test_the_log_variance_is_periodic_in_an_angle():
    """The head sees an angle through sin and cos only: a turn of 2 pi changes nothing."""
    torch.manual_seed(0)
    cfg = ModelConfig(type="VIN_P", hidden_size=8, num_layers=1, max_epochs=2)
    model = MODELS["VIN_P"](2, 1, cfg, PENDULUM_TASK, 0, PENDULUM_DT)
    model.fit(damped_pendulum_data(100, seed=2), np.random.default_rng(0))
    obs, action = torch.randn(1, 9, 2), torch.randn(1, 9, 1)
    turned = obs + torch.tensor([2 * np.pi, 0.0])
    view = model.planning_view()
    torch.testing.assert_close(view.distribution(turned, action)[1], view.distribution(obs, action)[1],
                               atol=1e-4, rtol=1e-4)
