"""GP-MPC (pets/control/gp_mpc.py): the known-action step against Monte Carlo, the chance
constraint against Monte Carlo, the plan's gradients against finite differences, SLSQP against
a wall on a point mass, the in-trial posterior update, the solver's failures, and a run."""

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import train
from pets.config import ConfigError, load_config
from pets.constraints import gaussian_box_margins
from pets.control.gp_mpc import (
    ChainedEvaluation,
    GPMPCAgent,
    _Evaluations,
    _step_jacobians,
    _terms_jacobian,
    autograd_evaluation,
    padded,
    plan_terms,
    predict_states,
    propagate_action,
    propagate_mean,
    solve_plan,
)
from pets.models.gp import ExactGP, GPParameters, fit_hyperparameters
from pets.models.gp_dynamics import gp_inputs
from pets.models.moments import Gaussian
from pets.models.sparse_gp import SparseGP
from pets.tasks import TASKS, Task

CONFIGS = Path(__file__).parents[1] / "configs"
ANGLES = (1,)  # state [position, angle], one action


def params(lengths, signal, noise, outputs):
    d = torch.float64
    return GPParameters(torch.log(torch.tensor(lengths, dtype=d)).expand(outputs, -1).clone(),
                        torch.log(torch.full((outputs,), signal, dtype=d)),
                        torch.log(torch.full((outputs,), noise, dtype=d)))


def swinging_gp(seed: int = 0) -> ExactGP:
    """A GP on inputs [position, sin, cos, action] -> delta [2] of a smooth made-up system."""
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(60, 2, generator=g, dtype=torch.float64)
    u = torch.rand(60, 1, generator=g, dtype=torch.float64) * 2 - 1
    delta = torch.cat([0.3 * u + 0.1 * torch.sin(x[:, 1:]), 0.4 * u - 0.2 * x[:, :1] * torch.cos(x[:, 1:])], 1)
    return ExactGP(gp_inputs(x, u, ANGLES), delta, params([1.0] * 4, 0.5, 0.05, 2))


def test_known_action_step_agrees_with_monte_carlo():
    gp = swinging_gp()
    state = Gaussian(torch.tensor([0.2, -0.5], dtype=torch.float64),
                     torch.tensor([[0.04, 0.01], [0.01, 0.09]], dtype=torch.float64))
    action = torch.tensor([0.6], dtype=torch.float64)
    predicted = propagate_action(state, action, gp, ANGLES)
    g = torch.Generator().manual_seed(1)
    x = state.mean + torch.randn(100_000, 2, generator=g, dtype=torch.float64) @ torch.linalg.cholesky(state.cov).T
    mean, var = gp.predict(gp_inputs(x, action.expand(len(x), 1), ANGLES))
    noise = torch.exp(2 * gp.params.log_noise_std)
    nxt = x + mean + torch.sqrt(var + noise) * torch.randn(mean.shape, generator=g, dtype=torch.float64)
    centred = nxt - nxt.mean(0)
    mc_cov = centred.T @ centred / len(nxt)
    scale = mc_cov.diagonal().sqrt()
    assert ((predicted.mean - nxt.mean(0)).abs() / scale).max() < 0.02
    assert ((predicted.cov - mc_cov).abs() / (scale[:, None] * scale[None])).max() < 0.03
    # From a known state the step is the GP's prediction at the point; Zero-Var's is its mean.
    point = Gaussian(state.mean, torch.zeros(2, 2, dtype=torch.float64))
    at_point = propagate_action(point, action, gp, ANGLES)
    mean, var = gp.predict(gp_inputs(state.mean, action, ANGLES)[None])
    torch.testing.assert_close(at_point.mean, state.mean + mean[0])
    torch.testing.assert_close(at_point.cov, torch.diag(var[0] + noise))
    torch.testing.assert_close(propagate_mean(state.mean, action, gp, ANGLES), state.mean + mean[0])


@pytest.mark.parametrize("lower, upper", [(-1.0, None), (None, 2.0), (-1.0, 2.0)])
def test_chance_margins_hold_the_probability_they_promise(lower, upper):
    delta, std = 0.05, torch.tensor([0.3], dtype=torch.float64)
    box = ((0, lower, upper),)
    g = torch.Generator().manual_seed(0)
    # Where the tightest margin is exactly 0, the probability inside is 1 - delta (a two-sided
    # box held symmetric around the mean: each tail delta / 2).
    if upper is None:
        mean = torch.tensor([lower + 1.6449 * 0.3], dtype=torch.float64)
    elif lower is None:
        mean = torch.tensor([upper - 1.6449 * 0.3], dtype=torch.float64)
    else:
        mean, std = torch.tensor([0.5], dtype=torch.float64), torch.tensor([1.5 / 1.9600], dtype=torch.float64)
    margins = gaussian_box_margins(mean, std, box, delta)
    assert margins.shape == (1 + (lower is not None and upper is not None),)
    assert margins.min().abs() < 1e-3
    samples = mean + std * torch.randn(400_000, generator=g, dtype=torch.float64)
    low, high = -np.inf if lower is None else lower, np.inf if upper is None else upper
    inside = ((samples >= low) & (samples <= high)).double().mean()
    assert abs(float(inside) - (1 - delta)) < 0.002
    # Further in: feasible margins and a higher probability; on the mean, the spread is ignored.
    assert (gaussian_box_margins(mean, 0.5 * std, box, delta) > 0).all()
    on_mean = [float(mean[0]) - lower] if lower is not None else []
    on_mean += [upper - float(mean[0])] if upper is not None else []
    torch.testing.assert_close(gaussian_box_margins(mean, std, box, None), torch.tensor(on_mean, dtype=torch.float64))


def wall_gp(points: int = 50) -> ExactGP:
    g = torch.Generator().manual_seed(3)
    scale = torch.tensor([0.3, 1.0, 1.0, 2.0], dtype=torch.float64)
    obs = torch.randn(points, 4, generator=g, dtype=torch.float64) * scale
    u = torch.rand(points, 1, generator=g, dtype=torch.float64) * 20 - 10
    delta = torch.cat([0.1 * obs[:, 2:] + 0.01 * u, 0.2 * torch.sin(obs[:, 1:2]) + 0.05 * u, 0.3 * u], 1)
    return ExactGP(gp_inputs(obs, u, TASKS["cartpole_pilco_wall"].angles), delta,
                   params([1.0, 2.0, 2.0, 1.0, 1.0, 8.0], 0.5, 0.05, 4))


@pytest.mark.parametrize("cost", ["saturating", "quadratic"])
def test_plan_gradients_agree_with_finite_differences(cost):
    task, gp = TASKS["cartpole_pilco_wall"], wall_gp()
    start = torch.tensor([-0.4, 0.1, -0.5, 0.2], dtype=torch.float64)
    for variant in ("var", "zero_var"):
        def terms(actions, variant=variant):
            return plan_terms(start, actions, gp, task, variant, 0.05, cost=cost)
        evaluations = _Evaluations(autograd_evaluation(terms), (4, 1))
        x = np.array([-3.0, 1.0, 4.0, -2.0])
        value, gradient = evaluations.objective(x)
        jacobian = evaluations.constraint_jacobian(x)
        assert jacobian.shape == (4, 4) and np.allclose(np.triu(jacobian, 1), 0)  # x_t depends on a_0 .. a_{t-1}
        step = 1e-5
        for i in range(4):
            e = np.eye(4)[i] * step
            with torch.no_grad():
                up, down = (terms(torch.tensor(x + s, dtype=torch.float64).reshape(4, 1)) for s in (e, -e))
            np.testing.assert_allclose(gradient[i], float(up[0] - down[0]) / (2 * step), rtol=1e-5, atol=1e-8)
            np.testing.assert_allclose(jacobian[:, i], ((up[1] - down[1]) / (2 * step)).numpy(), rtol=1e-5, atol=1e-8)
        assert np.isfinite(value)


def _assert_same_evaluation(got, want):
    for a, b in zip(got, want):
        torch.testing.assert_close(a.double(), b.double(), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("variant, cost", [("var", "saturating"), ("mean", "saturating"), ("zero_var", "saturating"),
                                           ("var", "quadratic"), ("zero_var", "quadratic")])
def test_chained_step_jacobians_give_the_autograd_gradient_and_jacobian(variant, cost):
    """``ChainedEvaluation`` (each step's Jacobians, chained over the horizon) against autograd
    through the whole horizon (``plan_terms``), whose gradients the finite-difference test checks."""
    task, gp = TASKS["cartpole_pilco_wall"], wall_gp()
    start = torch.tensor([-0.4, 0.1, -0.5, 0.2], dtype=torch.float64)
    actions = torch.tensor([[-3.0], [1.0], [4.0], [-2.0], [0.5]], dtype=torch.float64)
    chained = ChainedEvaluation(task, variant, 0.05, True, compiled=False, cost=cost)(start, actions, gp)
    want = autograd_evaluation(lambda a: plan_terms(start, a, gp, task, variant, 0.05, cost=cost))(actions)
    assert chained[3].shape == (5, 5) and chained[1].shape == (5,)
    _assert_same_evaluation(chained, want)
    # No constraints:
    free = ChainedEvaluation(task, variant, 0.05, False, compiled=False, cost=cost)(start, actions, gp)
    assert free[1].shape == (0,) and free[3].shape == (0, 5)
    torch.testing.assert_close(free[2], want[2], rtol=1e-9, atol=1e-12)


def test_a_padded_training_set_gives_the_same_moments():
    """``padded``: zero-weight copies of a training input change no moment (exact GP and FITC)."""
    gp = wall_gp(30)
    sparse = SparseGP(gp.inputs, gp.targets, gp.inputs[::3], gp.params)
    g = torch.Generator().manual_seed(8)
    mean = torch.randn(6, generator=g, dtype=torch.float64)
    root = 0.3 * torch.randn(6, 6, generator=g, dtype=torch.float64)
    cov = root @ root.T
    for model in (gp, sparse):
        want, got = model.moment_match(mean, cov), padded(model, len(model.inputs) + 7).moment_match(mean, cov)
        assert len(padded(model, len(model.inputs) + 7).inputs) == len(model.inputs) + 7
        for a, b in zip(got, want):
            torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


def test_compiled_chain_gives_the_eager_numbers_at_every_training_set_size(monkeypatch):
    """``gp_mpc.compile``: the compiled step graphs give the eager chain's numbers (to rounding)
    for the chance-constrained and the certainty-equivalent step; one graph serves a GP that
    grows point by point within a block of ``TRAINING_SET_BLOCK`` (the in-trial update), and
    crossing into the next block compiles one more; nothing fell back to eager."""
    import torch._dynamo.utils

    task, full = TASKS["cartpole_pilco_wall"], wall_gp(102)
    start = torch.tensor([-0.4, 0.1, -0.5, 0.2], dtype=torch.float64)
    actions = torch.tensor([[-3.0], [1.0], [4.0]], dtype=torch.float64)
    torch._dynamo.reset()
    monkeypatch.setattr(ChainedEvaluation, "_compiled", {"step": None, "terms": None, "failed": False})
    counts = []
    for variant, points in (("var", 99), ("var", 100), ("var", 101), ("zero_var", 99)):
        gp = ExactGP(full.inputs[:points], full.targets[:points], full.params)
        chained = ChainedEvaluation(task, variant, 0.05, True)
        compiled = chained(start, actions, gp)
        eager = ChainedEvaluation(task, variant, 0.05, True, compiled=False)(start, actions, gp)
        _assert_same_evaluation(compiled, eager)
        assert chained.eager_fallbacks == 0
        counts.append(torch._dynamo.utils.counters["stats"]["unique_graphs"])
    assert not ChainedEvaluation._compiled["failed"]
    assert counts[0] >= 2  # the step's and the terms' graphs were compiled
    assert counts[1] == counts[0] and counts[2] == counts[0] + 1  # 99 and 100 points: one graph; 101: one more


def test_a_compiler_that_fails_warns_once_and_gp_mpc_plans_eagerly(monkeypatch, broken_compiler):
    monkeypatch.setattr(ChainedEvaluation, "_compiled", {"step": None, "terms": None, "failed": False})
    task, gp = TASKS["cartpole_pilco_wall"], wall_gp(20)
    start, actions = torch.zeros(4, dtype=torch.float64), torch.ones(3, 1, dtype=torch.float64)
    chained = ChainedEvaluation(task, "var", 0.05, True)
    with pytest.warns(UserWarning, match="gp_mpc.compile: torch.compile cannot compile here .*C\\+\\+ compiler"):
        got = chained(start, actions, gp)
    want = autograd_evaluation(lambda a: plan_terms(start, a, gp, task, "var", 0.05))(actions)
    _assert_same_evaluation(got, want)
    assert ChainedEvaluation._compiled["failed"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once: the next evaluation plans eagerly without a word
        _assert_same_evaluation(chained(start, actions, gp), want)


# --- a 1-D point mass x' = x + u, u in [-0.5, 0.5], a cost at x = -2 and a wall at x >= -1 ----
POINT_MASS = Task(name="point_mass", env_id="none", reward_fn=None,
                  saturating_cost=(torch.tensor([-2.0], dtype=torch.float64), torch.ones(1, 1, dtype=torch.float64)),
                  constraints=((0, -1.0, None),))


def point_mass_gp(seed: int = 0, points: int = 40, high: float = 1.0) -> ExactGP:
    """A GP fitted to ``points`` transitions ``x' = x + u`` (noisy), ``x`` uniform in [-3, high]."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(points, 1, generator=g, dtype=torch.float64) * (high + 3) - 3
    u = torch.rand(points, 1, generator=g, dtype=torch.float64) - 0.5
    y = u + 0.05 * torch.randn(points, 1, generator=g, dtype=torch.float64)
    fitted, _ = fit_hyperparameters(torch.cat([x, u], 1), y, steps=50)
    return ExactGP(torch.cat([x, u], 1), y, fitted)


def plan_point_mass(gp, variant, constrained=True):
    start = torch.zeros(1, dtype=torch.float64)
    result = solve_plan(autograd_evaluation(lambda a: plan_terms(start, a, gp, POINT_MASS, variant, 0.05, constrained)),
                        np.zeros((6, 1)), np.array([-0.5]), np.array([0.5]), iterations=50, tolerance=1e-8)
    with torch.no_grad():
        means, covs = predict_states(start, torch.tensor(result.actions), gp, (), variant != "zero_var")
    return result, means[:, 0].numpy(), covs[:, 0, 0].sqrt().numpy()


def test_slsqp_stops_at_the_wall_and_the_chance_constraint_keeps_further_off():
    gp = point_mass_gp()
    free, free_mean, _ = plan_point_mass(gp, "var", constrained=False)
    mean_only, mean_mean, _ = plan_point_mass(gp, "mean")
    chance, chance_mean, chance_std = plan_point_mass(gp, "var")
    zero_var, zero_mean, _ = plan_point_mass(gp, "zero_var")
    for result in (free, mean_only, chance, zero_var):
        assert not result.failed
        assert (np.abs(result.actions) <= 0.5 + 1e-9).all()
    assert free_mean.min() < -1.5  # the cost pulls the unconstrained plan across the wall
    assert mean_mean.min() >= -1.0 - 1e-4 and mean_mean.min() < -0.98  # up to the wall, no further
    assert zero_mean.min() >= -1.0 - 1e-4 and zero_mean.min() < -0.98
    assert (chance_mean - 1.6449 * chance_std >= -1.0 - 1e-4).all()  # 95% on the safe side
    assert chance_mean.min() > mean_mean.min() + 0.05  # more conservative than on the mean


def test_far_from_the_target_the_saturating_plan_stays_put_and_the_quadratic_one_heads_back():
    """The point mass 12 from its target (width 1): the saturating cost is 1 to rounding over the
    whole horizon and SLSQP stops at its warm start; the quadratic cost (the paper's under state
    constraints) still has a slope, and its plan pushes towards the target at the bound."""
    gp = point_mass_gp(seed=1, points=80, high=12.0)
    start = torch.tensor([10.0], dtype=torch.float64)
    plans = {}
    for cost in ("saturating", "quadratic"):
        result = solve_plan(autograd_evaluation(lambda a, cost=cost: plan_terms(start, a, gp, POINT_MASS, "var", 0.05,
                                                                                 False, cost)),
                            np.zeros((6, 1)), np.array([-0.5]), np.array([0.5]), iterations=50, tolerance=1e-9)
        assert not result.failed
        plans[cost] = result
    assert plans["saturating"].iterations <= 1 and np.abs(plans["saturating"].actions).max() < 1e-6
    assert (plans["quadratic"].actions <= -0.5 + 1e-6).all()


def test_solver_failures_fall_back_to_the_best_point_seen():
    lower, upper = np.array([-1.0]), np.array([1.0])

    def infeasible(actions):  # the constraint asks for a sum of 100 from actions in [-1, 1]
        return actions.square().sum(), (actions.sum() - 100.0).reshape(1)
    result = solve_plan(autograd_evaluation(infeasible), np.zeros((3, 1)), lower, upper, iterations=20, tolerance=1e-8)
    assert result.failed and np.allclose(result.actions, 1.0)  # the least infeasible point
    calls = []

    def breaks_down(actions):
        calls.append(1)
        if len(calls) > 2:
            raise torch.linalg.LinAlgError("singular")
        return (actions - 0.5).square().sum(), actions.new_zeros(0)
    result = solve_plan(autograd_evaluation(breaks_down), np.full((3, 1), 0.2), lower, upper, iterations=20,
                        tolerance=1e-8)
    assert result.failed and "LinAlgError" in result.message
    assert np.allclose(result.actions, 0.2)  # the warm start: still the best evaluated point


def test_a_breakdown_at_the_clipped_end_point_keeps_the_best_point(monkeypatch):
    """SLSQP may end a hair outside the bounds; the clipped point is new, and its evaluation can
    fail as any other: the best point evaluated is applied, not an error raised."""
    import scipy.optimize

    lower, upper = np.array([-1.0]), np.array([1.0])

    def evaluate_once_and_overshoot(fun, x0, jac, **_):
        fun(x0)
        return scipy.optimize.OptimizeResult(x=np.full_like(x0, 1.0 + 1e-9), success=True, status=0, nit=1,
                                             message="ok")

    monkeypatch.setattr(scipy.optimize, "minimize", evaluate_once_and_overshoot)

    def terms(actions):
        if (actions >= 1.0).all():
            raise torch.linalg.LinAlgError("singular")
        return (actions - 0.5).square().sum(), actions[:, 0] + 1.0
    result = solve_plan(autograd_evaluation(terms), np.full((3, 1), 0.2), lower, upper, iterations=5, tolerance=1e-8)
    assert result.failed and "clipped end point" in result.message
    assert np.allclose(result.actions, 0.2)


class _Model:
    def __init__(self, gp):
        self.gp = gp


@pytest.mark.parametrize("sparse", [False, True])
def test_a_new_transition_moves_the_posterior_and_keeps_the_hyperparameters(sparse):
    gp = swinging_gp()
    if sparse:
        gp = SparseGP(gp.inputs, gp.targets, gp.inputs[::3], gp.params)
    cfg = load_config(None, ["controller=gp_mpc", "model.type=GP", "task=cartpole_pilco_wall"]).gp_mpc
    task = Task(name="toy", env_id="none", reward_fn=None, angles=ANGLES,
                saturating_cost=(torch.zeros(4, dtype=torch.float64), torch.eye(4, dtype=torch.float64)))
    agent = GPMPCAgent(_Model(gp), task, cfg, np.array([-1.0]), np.array([1.0]))
    obs, action = np.array([2.5, 1.0]), np.array([0.9])  # away from the data (positions ~ N(0, 1))
    target = np.array([0.8, -0.6])  # the observed state difference
    point = gp_inputs(torch.tensor(obs), torch.tensor(action), ANGLES)[None]
    before_mean, before_var = gp.predict(point)
    agent.observe(obs, action, obs + target)
    after_mean, after_var = agent.gp.predict(point)
    assert ((after_mean[0].numpy() - target) ** 2 < (before_mean[0].numpy() - target) ** 2).all()
    assert (after_var < before_var).all()
    for old, new in zip(gp.params, agent.gp.params):
        torch.testing.assert_close(old, new)
    data = agent.gp.data[0] if sparse else agent.gp.inputs
    assert len(data) == 61
    if sparse:
        torch.testing.assert_close(agent.gp.inputs, gp.inputs)  # the inducing inputs kept
    assert agent.model.gp is gp  # the fitted model is untouched; the next episode starts from it
    agent.reset()
    assert agent.gp is gp


def test_gp_mpc_config_is_validated():
    with pytest.raises(ConfigError, match="'controller'.*model.type=GP"):
        load_config(None, ["controller=gp_mpc"])
    with pytest.raises(ConfigError, match="'gp_mpc.variant'"):
        load_config(None, ["controller=gp_mpc", "model.type=GP", "gp_mpc.variant=chance"])
    with pytest.raises(ConfigError, match="'gp_mpc.cost'.*saturating or quadratic"):
        load_config(None, ["controller=gp_mpc", "model.type=GP", "gp_mpc.cost=huber"])
    with pytest.raises(ConfigError, match="'gp_mpc.delta'"):
        load_config(None, ["controller=gp_mpc", "model.type=GP", "gp_mpc.delta=0.6"])
    with pytest.raises(ConfigError, match="'gp_mpc.constrained'.*declares no state constraints"):
        load_config(None, ["controller=gp_mpc", "model.type=GP", "task=cartpole_pilco"])
    assert not load_config(None, ["controller=gp_mpc", "model.type=GP", "task=cartpole_pilco",
                                  "gp_mpc.constrained=false"]).gp_mpc.constrained
    cfg = load_config(CONFIGS / "cartpole_pilco_wall_gpmpc.yaml")
    assert cfg.controller == "gp_mpc" and cfg.gp_mpc.variant == "var" and cfg.task == "cartpole_pilco_wall"


def test_act_feeds_the_last_transition_in_and_warm_starts_from_the_shifted_plan(monkeypatch):
    import pets.control.gp_mpc as gp_mpc

    gp = wall_gp(20)
    cfg = load_config(None, ["controller=gp_mpc", "model.type=GP", "task=cartpole_pilco_wall",
                             "gp_mpc.horizon=4", "gp_mpc.iterations=3", "gp_mpc.compile=false"]).gp_mpc
    agent = GPMPCAgent(_Model(gp), TASKS["cartpole_pilco_wall"], cfg, np.array([-10.0]), np.array([10.0]))
    calls = []  # (warm start, GP size, result) of each solve
    solve = gp_mpc.solve_plan

    def recording(evaluate, warm, *rest):
        result = solve(evaluate, warm, *rest)
        calls.append((warm.copy(), len(agent.gp.inputs), result))
        return result

    monkeypatch.setattr(gp_mpc, "solve_plan", recording)
    first = agent.act(np.zeros(4))
    second = agent.act(np.array([0.01, 0.1, 0.2, 0.05]))
    (warm0, size0, result0), (warm1, size1, result1) = calls
    assert (size0, size1) == (20, 21)  # the first step's transition entered before the second plan
    observed = gp_inputs(torch.zeros(4, dtype=torch.float64), torch.as_tensor(first), (1,))  # the wall task: angle 1
    torch.testing.assert_close(agent.gp.inputs[-1], observed)
    np.testing.assert_array_equal(first, result0.actions[0])
    np.testing.assert_array_equal(second, result1.actions[0])
    np.testing.assert_array_equal(warm0, np.zeros((4, 1)))  # the middle of the action range
    # the shift: the first plan's actions 1.. then its last again
    np.testing.assert_array_equal(warm1, np.concatenate([result0.actions[1:], result0.actions[-1:]]))
    assert not np.allclose(result0.actions, 0.0) and agent.model.gp is gp


def test_restarts_at_a_trials_first_step_apply_the_best_plan_and_draw_the_same_on_resume(monkeypatch):
    """gp_mpc.restarts=3: the first step also solves from 3 random plans within the bounds and
    applies the best ranked result; later steps solve once, from the shifted plan. The random
    plans come from the seed and the episode: a new agent given the first one's state draws the
    same next episode, and another episode draws others."""
    import pets.control.gp_mpc as gp_mpc

    gp = wall_gp(20)
    cfg = load_config(None, ["controller=gp_mpc", "model.type=GP", "task=cartpole_pilco_wall", "gp_mpc.horizon=4",
                             "gp_mpc.iterations=3", "gp_mpc.compile=false", "gp_mpc.restarts=3"]).gp_mpc
    warms = []

    def solve(evaluate, warm, lower, upper, iterations, tolerance):  # ranks a plan by its first action
        warms.append(warm.copy())
        return gp_mpc.PlanResult(warm + 0.5, False, 1, False, 1, "ok", (True, float(warm[0, 0])))

    monkeypatch.setattr(gp_mpc, "solve_plan", solve)
    lower, upper = np.array([-10.0]), np.array([10.0])
    agent = GPMPCAgent(_Model(gp), TASKS["cartpole_pilco_wall"], cfg, lower, upper, seed=7)
    first = agent.act(np.zeros(4))
    assert len(warms) == 4 and np.array_equal(warms[0], np.zeros((4, 1)))  # the middle, then 3 random
    random_plans = np.stack(warms[1:])
    assert (np.abs(random_plans) <= 10).all() and len({p[0, 0] for p in random_plans}) == 3
    best = max(warms, key=lambda w: w[0, 0])
    np.testing.assert_array_equal(first, best[0] + 0.5)
    agent.act(np.full(4, 0.01))
    assert len(warms) == 5  # the second step: one solve
    np.testing.assert_array_equal(warms[4], np.concatenate([best[1:], best[-1:]]) + 0.5)
    assert agent.episode_report(np.zeros(0))[0]["gp_mpc/restart_won"] == float(best[0, 0] > 0)
    # The next episode draws other plans; an agent restored from this one's state draws the same.
    state = agent.state_dict()
    agent.reset()
    agent.act(np.zeros(4))
    resumed = GPMPCAgent(_Model(gp), TASKS["cartpole_pilco_wall"], cfg, lower, upper, seed=7)
    resumed.load_state_dict(state)
    resumed.reset()
    resumed.act(np.zeros(4))
    np.testing.assert_array_equal(np.stack(warms[6:9]), np.stack(warms[10:13]))
    assert not np.allclose(np.stack(warms[6:9]), random_plans)


def test_a_tiny_gp_mpc_run_on_the_wall_completes(tmp_path):
    assert train.main(["--config", str(CONFIGS / "cartpole_pilco_wall_gpmpc.yaml"), f"run_dir={tmp_path}",
                       "trials=1", "trial_length=6", "gp_mpc.horizon=3", "gp_mpc.iterations=3", "gp_mpc.compile=false",
                       "model.gp_iterations=10", "tensorboard=false", "progress=false"]) == 0
    (run_dir,) = tmp_path.iterdir()
    rows = [json.loads(line) for line in (run_dir / "trials.jsonl").read_text().splitlines()]
    assert [r["trial"] for r in rows] == [0, 1]
    assert "eval/violation" in rows[1] and "gp_mpc/solver_failures" in rows[1]
    assert 1 <= rows[1]["eval/steps"] <= 6


def test_gp_mpc_reward_makes_the_plan_minimise_the_named_cost():
    """``gp_mpc.reward=sharp``: both evaluations of the plan (autograd and the chained Jacobians)
    give, as Zero-Var's objective, the sharp reward's cost summed over the predicted means."""
    from pets.tasks.cartpole import pilco_cartpole_reward, pilco_cartpole_sharp_reward

    task, gp = TASKS["cartpole_pilco_wall"], wall_gp(20)
    start = torch.tensor([-0.2, 2.8, 0.3, -0.5], dtype=torch.float64)
    actions = torch.linspace(-4, 6, 5, dtype=torch.float64)[:, None]
    means, _ = predict_states(start, actions, gp, tuple(task.angles), variance=False)
    objectives = {}
    for reward, reward_fn in (("task", pilco_cartpole_reward), ("sharp", pilco_cartpole_sharp_reward)):
        cfg = load_config(None, ["controller=gp_mpc", "model.type=GP", "task=cartpole_pilco_wall",
                                 "gp_mpc.variant=zero_var", f"gp_mpc.reward={reward}", "gp_mpc.compile=false"]).gp_mpc
        agent = GPMPCAgent(_Model(gp), task, cfg, np.array([-10.0]), np.array([10.0]))
        expected = -reward_fn(None, None, means).sum()
        planned = agent.task
        eager = autograd_evaluation(lambda a, planned=planned: plan_terms(start, a, gp, planned, "zero_var", 0.05))(
            actions)
        agent.chained.compiled = False  # the agent's own chain, eagerly
        chained = agent.chained(start, actions, gp)
        torch.testing.assert_close(eager[0], expected)
        torch.testing.assert_close(chained[0], expected)
        torch.testing.assert_close(chained[2], eager[2])
        objectives[reward] = float(expected)
    assert abs(objectives["sharp"] - objectives["task"]) > 0.1


def test_the_trace_benchmark_replays_a_runs_trial(tmp_path, monkeypatch):
    """``benchmarks/gp_mpc_trace.py`` claims its trial is the run's: from scratch, trial 1, and from
    the run's checkpoint (``--run``), trial 2, each with the same actions and return as
    ``train.py``'s, SLSQP's iterations within the budget, and the plans' predicted states and
    costs. On the chained evaluation that ``gp_mpc.compile`` runs, its graphs eager here (no
    compile in a test)."""
    monkeypatch.syspath_prepend(str(CONFIGS.parent / "benchmarks"))
    import gp_mpc_trace

    monkeypatch.setattr(ChainedEvaluation, "_graphs", classmethod(lambda cls: (_step_jacobians, _terms_jacobian)))
    overrides = ["trial_length=6", "gp_mpc.horizon=3", "gp_mpc.iterations=3", "gp_mpc.compile=true",
                 "model.gp_iterations=10", "tensorboard=false", "progress=false"]
    assert train.main(["--config", str(CONFIGS / "cartpole_pilco_wall_gpmpc.yaml"), f"run_dir={tmp_path / 'run'}",
                       "trials=2", *overrides]) == 0
    (run_dir,) = (tmp_path / "run").iterdir()
    rows = {row["trial"]: row for row in map(json.loads, (run_dir / "trials.jsonl").read_text().splitlines())}
    with np.load(run_dir / "buffer.npz", allow_pickle=False) as buffer:
        actions = buffer["action"]
    ends = {1: len(actions) - int(rows[2]["eval/steps"]), 2: len(actions)}
    for trial, where in ((1, []), (2, ["--run", str(run_dir)])):
        out = tmp_path / f"trace{trial}"
        monkeypatch.setattr(sys, "argv", ["gp_mpc_trace.py", "--trial", str(trial), "--out", str(out), *where,
                                          *overrides])
        gp_mpc_trace.main()
        trace = json.loads((out / "gp_mpc_trace.json").read_text())
        assert trace["trial_return"] == rows[trial]["eval/return"], trial
        steps = int(rows[trial]["eval/steps"])
        np.testing.assert_array_equal(np.array([step["action"] for step in trace["steps"]], actions.dtype),
                                      actions[ends[trial] - steps:ends[trial]])
        assert all(1 <= step["iterations"] <= 3 for step in trace["steps"])
        # The plan solved, whose first action is the one applied, and its predicted states over the
        # horizon (3 steps of the 4-entry state), spread > 0.
        for step in trace["steps"]:
            assert np.shape(step["plan"]) == (3, 1) and step["plan"][0] == step["action"]
            assert np.shape(step["plan_mean"]) == (3, 4) and np.min(step["plan_std"]) > 0
            # The plan's cost at its predicted means, spread dropped, is the env's reward summed
            # over those states (the tip's formula, not the moments' matrices).
            means = torch.tensor(step["plan_mean"], dtype=torch.float64)
            reward = TASKS["cartpole_pilco_wall"].reward_fn(None, None, means)
            assert step["plan_cost_at_means"] == pytest.approx(-float(reward.sum()), rel=1e-9)
            # Its expected cost, on the same means, is moved by their spread (> 0 above).
            assert 0 < step["plan_cost"] <= 3 and step["plan_cost"] != step["plan_cost_at_means"]
        assert trace["metrics"]["gp_mpc/iterations_mean"] == rows[trial]["gp_mpc/iterations_mean"]
