"""State constraints and chance-constrained planning: the box functions, the violation
probability propagation estimates, the feasibility-first order, planners that pick the safe
plan, the cart-pole wall ending a trial, and the config keys."""

import dataclasses
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from pets.config import ConfigError, PlannerConfig, RefineConfig, load_config
from pets.constraints import box_violated, box_violation
from pets.control.mpc import MPCAgent
from pets.planning.chance import feasibility_first_scores
from pets.planning.propagation import rollout_outcomes, trajectory_outcomes
from pets.rollout import run_episode, scratch_buffer
from pets.tasks import PILCO_WALL, Task, get_task
from tests.test_propagation import constant_model, step_reward


# --- the box ---------------------------------------------------------------------------------
def test_violation_is_the_distance_outside_the_box():
    constraints = ((0, -0.7, None), (1, -1.0, 2.0))
    obs = torch.tensor([[0.0, 0.0], [-1.0, 0.0], [-0.7, 2.0], [-0.9, 3.5], [5.0, -4.0]])
    # by hand: inside; 0.3 past x >= -0.7; on both bounds (allowed); 0.2 + 1.5; 0 + 3.0
    torch.testing.assert_close(box_violation(obs, constraints), torch.tensor([0.0, 0.3, 0.0, 1.7, 3.0]))
    assert box_violated(obs, constraints).tolist() == [False, True, False, True, True]
    assert box_violated(torch.tensor([[math.nan, 0.0]]), constraints).item()  # diverged: not safe
    assert box_violation(obs[None], constraints).shape == (1, 5)  # any leading batch shape


def test_a_constraint_without_bounds_is_refused():
    with pytest.raises(ValueError, match="observation 2"):
        Task("bad", "none", step_reward, constraints=((2, None, None),))
    with pytest.raises(ValueError, match="above upper"):
        Task("bad", "none", step_reward, constraints=((0, 1.0, 0.0),))


# --- the violation probability propagation estimates -----------------------------------------
WALL_AT_25 = Task("walled", "none", step_reward, constraints=((0, None, 25.0),))


@pytest.mark.parametrize("mode", ["ts_inf", "ts1", "expectation", "ds"])
def test_a_particle_violates_exactly_when_its_trajectory_crosses(mode):
    """Members move the state by 1, 10, 100 or 1000 a step; the state only grows, so a
    trajectory crossed 25 in 3 steps iff it ended above 25, i.e. iff its return is above 25."""
    outcome = rollout_outcomes(constant_model().planning_view(), WALL_AT_25, torch.zeros(1), torch.zeros(400, 3, 1),
                               mode=mode, particles=1, generator=torch.Generator().manual_seed(0), violations=True)
    torch.testing.assert_close(outcome.violation, (outcome.returns > 25).float())
    if mode in ("ts_inf", "expectation"):  # one speed per trajectory (return / 3): by step, crossed once k * speed > 25
        expected = [[float((step + 1) * r / 3 > 25) for step in range(3)] for r in outcome.returns.tolist()]
        assert outcome.violation_by_step.tolist() == expected
    if mode == "ts_inf":  # a quarter of the particles ride member 0 (3 after 3 steps): safe
        assert outcome.violation.mean().item() == 0.75


def test_violation_probability_is_the_fraction_of_particles():
    """TS-inf deals the 400 particles evenly to the 4 members: 100 ride member 0 (safe), so
    the violations over all candidates average exactly 3/4, each candidate's in steps of 1/8."""
    outcome = rollout_outcomes(constant_model().planning_view(), WALL_AT_25, torch.zeros(1), torch.zeros(50, 3, 1),
                               mode="ts_inf", particles=8, generator=torch.Generator().manual_seed(1),
                               violations=True)
    eighths = outcome.violation * 8
    torch.testing.assert_close(eighths, eighths.round())
    assert outcome.violation.mean().item() == 0.75
    # A particle on member 0 returns 3, any other at least 30: the mean return bounds the count.
    safe = 1 - outcome.violation
    assert (outcome.returns >= safe * 3 + (1 - safe) * 30 - 1e-3).all()
    assert (outcome.returns <= safe * 3 + (1 - safe) * 3000 + 1e-3).all()


def noisy_walk(std=0.5):
    """Each step adds N(0, std^2) (one probabilistic member, zero mean)."""
    model = constant_model(torch.zeros(1), probabilistic=True)
    with torch.no_grad():
        model.ensemble.head.bias[:, 0, 1] = math.log(std**2)
        model.ensemble.max_logvar.fill_(5.0)
        model.ensemble.min_logvar.fill_(-20.0)
    return model


def test_one_step_violation_probability_matches_the_normal_tail():
    task = Task("bound", "none", step_reward, constraints=((0, None, 0.4),))
    outcome = rollout_outcomes(noisy_walk().planning_view(), task, torch.zeros(1), torch.zeros(40, 1, 1),
                               mode="ts_inf", particles=500, generator=torch.Generator().manual_seed(0),
                               violations=True)
    tail = 0.5 * math.erfc(0.4 / 0.5 / math.sqrt(2))  # P(N(0, 0.5^2) > 0.4) = 0.2119
    assert abs(outcome.violation.mean().item() - tail) < 0.01  # 20000 draws: std 0.003


def test_horizon_violation_probability_matches_monte_carlo():
    """P(a Gaussian random walk leaves [-1, 0.8] within 4 steps), against numpy's own walks."""
    task = Task("band", "none", step_reward, constraints=((0, -1.0, 0.8),))
    outcome = rollout_outcomes(noisy_walk().planning_view(), task, torch.zeros(1), torch.zeros(40, 4, 1),
                               mode="ts_inf", particles=500, generator=torch.Generator().manual_seed(0),
                               violations=True)
    walks = np.cumsum(np.random.default_rng(0).normal(0.0, 0.5, size=(200_000, 4)), axis=1)
    expected = ((walks > 0.8) | (walks < -1.0)).any(1).mean()
    assert abs(outcome.violation.mean().item() - expected) < 0.012  # 4 std of 20000 draws


@pytest.mark.parametrize("mode", ["ts_inf", "ts1", "ds"])
def test_violation_probability_up_to_each_step_matches_monte_carlo(mode):
    """The same walk: P(left [-1, 0.8] by step t) for every t against numpy's walks; the last
    step's is the whole horizon's, and the probabilities never decrease along the horizon."""
    task = Task("band", "none", step_reward, constraints=((0, -1.0, 0.8),))
    outcome = rollout_outcomes(noisy_walk().planning_view(), task, torch.zeros(1), torch.zeros(40, 4, 1),
                               mode=mode, particles=500, generator=torch.Generator().manual_seed(2),
                               violations=True)
    walks = np.cumsum(np.random.default_rng(1).normal(0.0, 0.5, size=(200_000, 4)), axis=1)
    expected = np.maximum.accumulate((walks > 0.8) | (walks < -1.0), axis=1).mean(0)  # [0.05, 0.20, 0.33, 0.43]
    by_step = outcome.violation_by_step
    assert by_step.shape == (40, 4)
    assert np.abs(by_step.mean(0).numpy() - expected).max() < 0.012  # 4 std of 20000 draws
    assert (by_step.diff(dim=1) >= 0).all()


def test_violations_after_the_termination_do_not_count_and_the_rest_costs():
    """Terminated at step 2 (state 2), the state goes on to 5; the bound 3 is crossed only after
    the end. Each step after the end counts reward_after_termination."""
    task = Task("ends", "none", step_reward, lambda o, a, n: n[..., 0] >= 2.0,
                constraints=((0, None, 3.0),), reward_after_termination=-7.0)
    states = torch.arange(6.0).view(6, 1, 1)  # [horizon + 1, batch, obs]
    returns, violated = trajectory_outcomes(task, states, torch.zeros(5, 1, 1), violations=True)
    assert returns.item() == 1 + 1 - 7 * 3 and violated.tolist() == [[0.0] * 5]
    returns, violated = trajectory_outcomes(Task("free", "none", step_reward, constraints=task.constraints),
                                            states, torch.zeros(5, 1, 1), violations=True)
    # Broken from state 4 (step 4) on, counted up to each step:
    assert returns.item() == 5 and violated.tolist() == [[0.0, 0.0, 0.0, 1.0, 1.0]]


def test_the_unconstrained_path_counts_nothing():
    outcome = rollout_outcomes(constant_model().planning_view(), WALL_AT_25, torch.zeros(1), torch.zeros(4, 3, 1),
                               mode="ts1", particles=2, generator=torch.Generator().manual_seed(0))
    assert outcome.violation is None
    with pytest.raises(ValueError, match="no constraints"):
        rollout_outcomes(constant_model().planning_view(), Task("free", "none", step_reward), torch.zeros(1),
                         torch.zeros(4, 3, 1), mode="ts1", particles=2, generator=torch.Generator(), violations=True)


# --- the feasibility-first order -------------------------------------------------------------
def test_scores_order_feasible_by_return_then_infeasible_by_violation():
    generator = torch.Generator().manual_seed(0)
    returns = torch.randn(300, generator=generator) * 10
    violation = torch.randint(0, 11, (300,), generator=generator) / 10  # ties on purpose
    returns[:5] = returns[5:10]  # and ties on return
    scores = feasibility_first_scores(returns, violation, delta=0.25)
    expected = sorted(range(300), key=lambda i: (violation[i].item() > 0.25,
                                                 violation[i].item() if violation[i].item() > 0.25 else 0.0,
                                                 -returns[i].item()))
    got = torch.argsort(-scores, stable=True).tolist()
    assert [(violation[i].item(), returns[i].item()) for i in got] == \
           [(violation[i].item(), returns[i].item()) for i in expected]
    feasible = violation <= 0.25
    torch.testing.assert_close(scores[feasible], returns[feasible].double())  # feasible ones keep their return
    assert scores[~feasible].max() < returns.min() - 1e9
    # Absolute scores: a lone infeasible candidate still ranks below a feasible one of another batch.
    lone = feasibility_first_scores(torch.tensor([1e6]), torch.tensor([0.5]), 0.25)
    assert lone.item() < feasibility_first_scores(torch.tensor([-1e6]), torch.tensor([0.0]), 0.25).item()


def test_scores_order_infeasible_by_safe_steps_then_probability():
    """Given the probability up to each step, infeasible candidates rank by how many steps stay
    within delta (more first), then by the whole horizon's probability, then by return; the
    feasible ones keep their return and rank first."""
    generator = torch.Generator().manual_seed(3)
    n, horizon, delta = 400, 6, 0.25
    increments = torch.randint(0, 3, (n, horizon), generator=generator) / 10  # ties on purpose
    by_step = torch.cumsum(increments, 1).clamp(max=1.0)
    returns = torch.randn(n, generator=generator) * 10
    scores = feasibility_first_scores(returns, by_step, delta)

    def key(i):
        total = by_step[i, -1].item()
        if total <= delta:
            return (0, 0, 0.0, -returns[i].item())
        return (1, int((by_step[i] > delta).sum()), total, -returns[i].item())
    expected = sorted(range(n), key=key)
    got = torch.argsort(-scores, stable=True).tolist()
    assert [key(i) for i in got] == [key(i) for i in expected]
    assert 0 < int((by_step[:, -1] <= delta).sum()) < n  # both kinds present
    # The 1-D form, the whole horizon's probability alone: infeasible ones by it, then return.
    total = by_step[:, -1]
    scores = feasibility_first_scores(returns, total, delta)

    def key_1d(i):
        return (total[i].item() > delta, total[i].item() if total[i].item() > delta else 0.0, -returns[i].item())
    got = torch.argsort(-scores, stable=True).tolist()
    assert [key_1d(i) for i in got] == [key_1d(i) for i in sorted(range(n), key=key_1d)]


@pytest.mark.parametrize("particles", [20, 40, 60, 100])
def test_a_fraction_of_particles_equal_to_delta_is_feasible(particles):
    """delta = 0.05 lets 1 of 20 (2 of 40, ...) cross, whatever float32 makes of k / P; one more is
    infeasible. Fractions as propagation makes them: a float32 mean over particles."""
    allowed = particles // 20
    crossed = torch.stack([(torch.arange(particles) < k).float().mean() for k in (allowed, allowed + 1)])
    for violation in (crossed, crossed[:, None].expand(2, 4)):  # the 1-D and the by-step form
        scores = feasibility_first_scores(torch.zeros(2), violation, 0.05)
        assert scores[0].item() == 0.0 and scores[1].item() < -1e11, (particles, violation)


def test_scores_leave_an_all_feasible_batch_alone_and_keep_diverged_last():
    returns = torch.tensor([1.0, -math.inf, 3.0])
    assert torch.equal(feasibility_first_scores(returns, torch.zeros(3), 0.05), returns.double())
    scores = feasibility_first_scores(returns, torch.tensor([0.5, 0.0, 1.0]), 0.05)
    assert scores[1] == -math.inf and scores[0] > scores[2]


# --- the planners pick the safe plan ---------------------------------------------------------
class PointMass:
    """A 1-D point mass ``x' = x + a`` (exact, one member) as a model with a planning view."""

    members, probabilistic, out_dim, learned_reward, learned_termination = 1, False, 1, False, False
    device = torch.device("cpu")

    def planning_view(self, dtype=torch.float32):
        return self

    def distribution(self, obs, action):
        return action, None

    def advance(self, obs, out):
        return obs + out, obs[..., :0]


WALL = 2.5
RIGHTWARD = Task("rightward", "none", lambda o, a, n: n[..., 0], constraints=((0, None, WALL),))
"""The reward is the position: running right (x = 1, 2, ..., 5: return 15) beats stopping at
the wall (x = 1, 2, 2.5, 2.5, 2.5: return 10.5), but crosses it."""


def plan_point_mass(optimizer, chance_constraint):
    cfg = PlannerConfig(optimizer=optimizer, horizon=5, population=300, elites=30, iterations=6,
                        propagation="ts_inf", particles=1, chance_constraint=chance_constraint)
    agent = MPCAgent(PointMass(), RIGHTWARD, cfg, np.array([-1.0]), np.array([1.0]),
                     torch.Generator().manual_seed(0))
    plan = agent.plan(np.zeros(1))
    positions = torch.cumsum(plan[:, 0], 0)
    return positions, positions.sum().item()


@pytest.mark.parametrize("optimizer", ["cem", "icem", "mppi"])
def test_planner_prefers_the_safe_plan_under_a_chance_constraint(optimizer):
    free_positions, free_return = plan_point_mass(optimizer, chance_constraint=False)
    safe_positions, safe_return = plan_point_mass(optimizer, chance_constraint=True)
    assert free_positions.max() > WALL + 0.5  # unconstrained: through the wall
    assert safe_positions.max() <= WALL  # constrained: never past it
    # ... and still near it (the best safe plan: 10.5; standing still: 0). MPPI averages the
    # feasible sequences, so its mean keeps a margin from the wall (8.3 here; CEM 9.9, iCEM 10.3).
    assert safe_return > 8.0
    assert free_return > safe_return


class DriftingPointMass(PointMass):
    """``x' = x + a - 1.5``, a in [-1, 1]: every plan moves left, 0.5 to 2.5 a step."""

    def distribution(self, obs, action):
        return action - 1.5, None


@pytest.mark.parametrize("optimizer", ["cem", "icem", "mppi"])
def test_with_no_safe_plan_the_planner_puts_the_crossing_latest(optimizer):
    """The wall at x >= -1.8 and the reward -x (leftward pays): no plan of 5 steps stays safe
    (the slowest reaches -2.0 at step 4). Ranked by safe steps the planner takes one that keeps
    at least the first 2 steps safe (3 at best: -0.5, -1.0, -1.5, a narrow target for 6
    iterations); ranked by the horizon's probability alone (1 for every plan) the return
    decides and it crosses at once."""
    task = Task("leftward", "none", lambda o, a, n: -n[..., 0], constraints=((0, -1.8, None),))
    positions = {}
    for order in ("safe_steps", "probability"):
        cfg = PlannerConfig(optimizer=optimizer, horizon=5, population=300, elites=30, iterations=6,
                            propagation="ts_inf", particles=1, chance_constraint=True, infeasible_order=order)
        agent = MPCAgent(DriftingPointMass(), task, cfg, np.array([-1.0]), np.array([1.0]),
                         torch.Generator().manual_seed(0))
        positions[order] = torch.cumsum(agent.plan(np.zeros(1))[:, 0] - 1.5, 0)
    assert (positions["safe_steps"][:2] >= -1.8).all(), positions["safe_steps"]
    assert positions["probability"][0] < -1.8, positions["probability"]


class NoisyPointMass(PointMass):
    """``x' = x + a + N(0, 0.2^2)``."""

    probabilistic = True

    def distribution(self, obs, action):
        return action, torch.full_like(action, math.log(0.2**2))


def test_chance_constrained_plan_keeps_its_violation_probability_below_delta():
    """With noise the plan must keep a margin from the wall; its probability of crossing,
    by numpy's own Monte Carlo of the planned sequence, stays near or below delta = 0.05."""
    cfg = PlannerConfig(optimizer="cem", horizon=5, population=300, elites=30, iterations=6,
                        propagation="ts_inf", particles=40, chance_constraint=True)
    agent = MPCAgent(NoisyPointMass(), RIGHTWARD, cfg, np.array([-1.0]), np.array([1.0]),
                     torch.Generator().manual_seed(0))
    plan = agent.plan(np.zeros(1))[:, 0].numpy()
    walks = np.cumsum(plan + np.random.default_rng(0).normal(0.0, 0.2, size=(100_000, 5)), axis=1)
    probability = (walks > WALL).any(1).mean()
    assert probability < 0.1  # delta, plus the planner's own sampling error with 40 particles
    assert plan.sum() > WALL - 1.0  # but it still goes most of the way


def test_chance_constraint_needs_a_constrained_task():
    with pytest.raises(ValueError, match="chance_constraint"):
        MPCAgent(PointMass(), Task("free", "none", step_reward), PlannerConfig(chance_constraint=True),
                 np.array([-1.0]), np.array([1.0]), torch.Generator())


# --- the wall in the env and the trial's metrics ---------------------------------------------
class Push:
    def __init__(self, force):
        self.force = force

    def reset(self):
        pass

    def act(self, obs):
        return np.array([self.force])


def test_the_wall_ends_the_trial_and_is_logged():
    task = get_task("cartpole_pilco_wall")
    env = task.make_env()
    metrics = run_episode(env, Push(-10.0), scratch_buffer(env, 40), 40, seed=0)
    assert metrics["eval/violation"] == 1.0 and metrics["eval/steps"] < 40
    last = env.unwrapped.data.qpos[0]
    assert last < PILCO_WALL
    buffer = scratch_buffer(env, 40)
    metrics = run_episode(env, Push(10.0), buffer, 40, seed=0)  # away from the wall
    assert metrics["eval/violation"] == 0.0 and metrics["eval/steps"] == 40
    # The planner's termination function agrees with the env's.
    data = buffer.transitions()
    assert not task.termination_fn(*(torch.as_tensor(x) for x in (data.obs, data.action, data.next_obs))).any()
    assert task.termination_fn(torch.zeros(1, 4), torch.zeros(1, 1), torch.tensor([[-0.71, 0, 0, 0]])).item()
    plain = gym.make("pets/CartpolePilco-v0")
    assert "eval/violation" not in run_episode(plain, Push(-10.0), scratch_buffer(plain, 40), 40, seed=0)


def test_a_wall_trial_logs_its_violation(tmp_path):
    from pets.build import build
    from pets.logger import Logger
    from pets.trainer import Trainer

    cfg = load_config(None, ["task=cartpole_pilco_wall", "trials=1", "video_every=0", "progress=false",
                             "model.ensemble_size=2", "model.hidden_size=8", "model.num_layers=1",
                             "model.max_epochs=1", "planner.horizon=3", "planner.population=8",
                             "planner.elites=2", "planner.iterations=1", "planner.particles=2",
                             "planner.chance_constraint=true"])
    trainer = Trainer(cfg, build(cfg, get_task(cfg.task)), tmp_path)
    logger = Logger(tmp_path, tensorboard=False, console=False)
    history = trainer.run(logger)
    logger.close()
    rows = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    assert [r["eval/violation"] for r in rows] == [r["eval/violation"] for r in history]
    assert all(r["eval/violation"] in (0.0, 1.0) for r in rows)
    assert all((r["eval/violation"] == 1.0) == (r["eval/steps"] < 40) for r in rows)


# --- config -----------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides, key", [
    (["planner.delta=1.5"], "planner.delta"),
    (["planner.delta=-0.1"], "planner.delta"),
    (["task=cartpole_pilco", "planner.chance_constraint=true"], "planner.chance_constraint"),
    (["task=Pendulum-v1", "planner.chance_constraint=true"], "planner.chance_constraint"),
    (["task=cartpole_pilco_wall", "planner.chance_constraint=true", "controller=pilco", "model.type=GP"],
     "planner.chance_constraint"),
    (["planner.chance_constraint=maybe"], "planner.chance_constraint"),
])
def test_bad_chance_constraint_keys_are_named(overrides, key):
    with pytest.raises(ConfigError, match=f"'{key}'"):
        load_config(None, overrides)


def test_chance_constraint_config_loads_for_a_constrained_task():
    cfg = load_config(None, ["task=cartpole_pilco_wall", "planner.chance_constraint=true", "planner.delta=0.1"])
    assert cfg.planner.chance_constraint and cfg.planner.delta == 0.1
    assert not load_config(None, []).planner.chance_constraint  # off by default: plans as before


class SquaredPush(PointMass):
    """``x' = x + a^2``: pushing either way moves right, so two safe plans (a = +-0.6) average to
    a = 0, which stays at the start."""

    def distribution(self, obs, action):
        return action**2, None


def test_an_averaged_plan_that_breaks_the_constraint_is_not_executed(monkeypatch):
    """An optimiser that returns the mean of what it scored (as CEM and MPPI do) can return a plan
    no candidate was: with x >= 0.25 required, +-0.6 are safe and their mean 0 is not. The agent
    then executes the best safe candidate it scored instead."""
    import pets.control.mpc as mpc
    from pets.planning.cem import Plan

    def averaging(objective, mean, std, lower, upper, *, cfg, generator, warm):
        candidates = torch.stack([torch.full_like(mean, 0.6), torch.full_like(mean, -0.6)])
        objective(candidates)
        return Plan(candidates.mean(0), None)

    monkeypatch.setitem(mpc.OPTIMIZERS, "cem", averaging)
    task = Task("away", "none", lambda o, a, n: -(a**2).sum(-1), constraints=((0, 0.25, None),))
    cfg = PlannerConfig(optimizer="cem", horizon=3, propagation="ts_inf", particles=1, chance_constraint=True)
    agent = MPCAgent(SquaredPush(), task, cfg, np.array([-1.0]), np.array([1.0]), torch.Generator().manual_seed(0))
    plan = agent.plan(np.zeros(1))
    assert torch.allclose(plan.abs(), torch.full_like(plan, 0.6))
    cfg_free = PlannerConfig(optimizer="cem", horizon=3, propagation="ts_inf", particles=1)
    free = MPCAgent(SquaredPush(), task, cfg_free, np.array([-1.0]), np.array([1.0]), torch.Generator().manual_seed(0))
    assert torch.equal(free.plan(np.zeros(1)), torch.zeros(3, 1))  # without the constraint: the mean, as returned


def test_with_no_feasible_candidate_the_averaged_plan_runs_only_if_it_ranks_no_lower(monkeypatch):
    """Where every candidate breaks the constraint (x <= -0.1, and x' = x + a^2 >= x), the
    infeasible are ranked by violation, then return: the average of +-0.6 (a = 0, return 0) ranks
    below both (return 1.08) and is not executed; with the reward reversed it ranks above, and is."""
    import pets.control.mpc as mpc
    from pets.planning.cem import Plan

    def averaging(objective, mean, std, lower, upper, *, cfg, generator, warm):
        candidates = torch.stack([torch.full_like(mean, 0.6), torch.full_like(mean, -0.6)])
        objective(candidates)
        return Plan(candidates.mean(0), None)

    monkeypatch.setitem(mpc.OPTIMIZERS, "cem", averaging)
    cfg = PlannerConfig(optimizer="cem", horizon=3, propagation="ts_inf", particles=1, chance_constraint=True)
    for sign, executed in ((1.0, 0.6), (-1.0, 0.0)):
        task = Task("nowhere", "none", lambda o, a, n, sign=sign: sign * (a**2).sum(-1), constraints=((0, None, -0.1),))
        agent = MPCAgent(SquaredPush(), task, cfg, np.array([-1.0]), np.array([1.0]), torch.Generator().manual_seed(0))
        plan = agent.plan(np.zeros(1))
        assert torch.allclose(plan.abs(), torch.full_like(plan, executed)), sign


def test_pilco_wall_cost_adds_the_violation_probability_against_monte_carlo():
    """PILCO's wall cost on a Gaussian state: the saturating cost plus the weight times the
    probability of being beyond the bounds, checked against 200k samples (a lower and an upper
    bound on two entries)."""
    from pets.constraints import gaussian_box_violation_probability
    from pets.control.pilco import saturating_cost, with_constraint_cost
    from pets.models.moments import Gaussian

    g = torch.Generator().manual_seed(0)
    mean = torch.tensor([-0.5, 2.8, 0.3, -0.4], dtype=torch.float64)
    A = torch.randn(4, 4, generator=g, dtype=torch.float64)
    cov = 0.1 * A @ A.T + 0.01 * torch.eye(4, dtype=torch.float64)
    constraints = ((0, -0.7, None), (2, None, 0.5))
    task = get_task("cartpole_pilco_wall")
    target, weight = task.saturating_cost
    plain = saturating_cost(task.angles, target, weight)
    walled = with_constraint_cost(plain, constraints, 2.0)
    state = Gaussian(mean, cov)
    x = mean + torch.randn(200_000, 4, generator=g, dtype=torch.float64) @ torch.linalg.cholesky(cov).T
    beyond = ((x[:, 0] < -0.7).double() + (x[:, 2] > 0.5).double()).mean()
    probability = gaussian_box_violation_probability(mean, cov.diagonal().sqrt(), constraints)
    assert abs(probability - beyond) < 0.005 and 0.05 < probability < 0.9
    torch.testing.assert_close(walled(state) - plain(state), 2.0 * probability)


def test_pilco_runs_on_the_wall_task_with_the_wall_as_cost(tmp_path):
    import train
    from tests.test_pilco import TINY_PILCO

    config = str(Path(__file__).parents[1] / "configs" / "cartpole_pilco_wall_pilco.yaml")
    assert train.main(["--config", config, *TINY_PILCO, f"run_dir={tmp_path}"]) == 0
    (run_dir,) = tmp_path.iterdir()
    rows = [json.loads(line) for line in (run_dir / "trials.jsonl").read_text().splitlines()]
    assert [row["trial"] for row in rows] == [0, 1] and "eval/violation" in rows[1]
    assert rows[1]["pilco/predicted_cost"] <= rows[1]["pilco/predicted_cost_before"]
    # The agent the config builds scores a state beyond the wall higher, by the config's weight,
    # than the same state without the wall's cost (pilco.constraint_cost=0).
    from types import SimpleNamespace

    import numpy as np

    from pets.control.pilco import PILCOAgent
    from pets.models.moments import Gaussian

    cfg = load_config(config, [])
    task = get_task(cfg.task)
    walled = PILCOAgent(SimpleNamespace(obs_dim=4), task, cfg.pilco, np.array([-10.0]), np.array([10.0]), 40,
                        torch.Generator().manual_seed(0))
    plain = PILCOAgent(SimpleNamespace(obs_dim=4), task, load_config(config, ["pilco.constraint_cost=0"]).pilco,
                       np.array([-10.0]), np.array([10.0]), 40, torch.Generator().manual_seed(0))
    d = torch.float64
    beyond = Gaussian(torch.tensor([-0.9, 0.0, 0.0, 0.0], dtype=d), 1e-4 * torch.eye(4, dtype=d))  # 20 std past it
    assert cfg.pilco.constraint_cost > 0
    torch.testing.assert_close(walled.cost(beyond) - plain.cost(beyond),
                               torch.tensor(cfg.pilco.constraint_cost, dtype=torch.float64))


def test_the_planner_maximises_the_planning_reward_it_is_told_to_and_keeps_the_constraint():
    # The task's own reward runs right (to the wall); its planning reward "leftward" runs left.
    task = dataclasses.replace(RIGHTWARD, planning_rewards={"leftward": lambda o, a, n: -n[..., 0]})
    for reward, refine in (("task", 0), ("leftward", 0), ("leftward", 3)):
        cfg = PlannerConfig(optimizer="icem", horizon=5, population=300, elites=30, iterations=6,
                            propagation="ts_inf", particles=1, chance_constraint=True, reward=reward,
                            refine=RefineConfig(steps=refine))
        agent = MPCAgent(PointMass(), task, cfg, np.array([-1.0]), np.array([1.0]), torch.Generator().manual_seed(0))
        positions = torch.cumsum(agent.plan(np.zeros(1))[:, 0], 0)
        if reward == "task":
            assert 2.0 < positions.max() <= WALL
        else:
            assert positions[-1] < -4.0, (refine, positions)  # full speed left: -5 at best
        assert agent.task.constraints == task.constraints and agent.task.name == task.name
