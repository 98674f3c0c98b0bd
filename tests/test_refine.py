"""Gradient refinement of sampled plans (pets.planning.refine, planner.refine.*)."""

import numpy as np
import pytest
import torch

from pets.config import PlannerConfig, RefineConfig
from pets.control.mpc import MPCAgent
from pets.models.ensemble import EnsembleModel
from pets.planning.refine import fixed_draw_returns, refine_sequences
from pets.tasks import TASKS, Task
from tests.test_constraints import RIGHTWARD, WALL, NoisyPointMass, PointMass

LOWER, UPPER = torch.tensor([-1.0, -2.0]), torch.tensor([1.0, 2.0])


def test_refinement_climbs_to_the_optimum_inside_the_bounds_and_stops_at_a_bound():
    """A concave return -|s - target|^2: from random starts Adam reaches a target inside the
    bounds, and where the target lies outside them the projected ascent ends on the bound."""
    targets = torch.tensor([[[0.3, -1.2]] * 4, [[1.7, 0.5]] * 4])  # [2, horizon 4, act 2]; 1.7 > upper 1
    starts = torch.rand(2, 4, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1

    def returns(sequences):
        return -((sequences - targets) ** 2).sum((1, 2))
    refined = refine_sequences(returns, starts, LOWER, UPPER, steps=300, lr=0.05)
    assert torch.allclose(refined[0], targets[0], atol=2e-3)
    assert torch.equal(refined[1, :, 0], torch.ones(4))  # clamped to the upper bound
    assert torch.allclose(refined[1, :, 1], targets[1, :, 1], atol=2e-3)
    assert ((refined >= LOWER) & (refined <= UPPER)).all()


def test_a_sequence_whose_return_is_not_finite_stays_where_it_is():
    starts = torch.zeros(2, 3, 2)

    def returns(sequences):
        value = -((sequences - 0.5) ** 2).sum((1, 2))
        return torch.stack([value[0], value[1] * torch.nan])
    refined = refine_sequences(returns, starts, LOWER, UPPER, steps=20, lr=0.05)
    assert torch.equal(refined[1], starts[1])
    assert (refined[0] > 0.4).all()


def test_a_sequence_whose_return_turns_non_finite_goes_back_to_its_last_finite_iterate():
    """Row 1's return is NaN from the 4th evaluation on (the iterate after 3 steps): it ends where
    it was at the 3rd (after 2 steps), as a run of 2 steps leaves it; row 0 goes on."""
    def counting_returns():
        calls = []

        def returns(sequences):
            value = -((sequences - 0.5) ** 2).sum((1, 2))
            calls.append(None)
            return value * torch.tensor([1.0, torch.nan if len(calls) > 3 else 1.0])
        return returns
    starts = torch.zeros(2, 3, 2)
    ten = refine_sequences(counting_returns(), starts, LOWER, UPPER, steps=10, lr=0.05)
    two = refine_sequences(counting_returns(), starts, LOWER, UPPER, steps=2, lr=0.05)
    assert torch.equal(ten[1], two[1])
    assert (ten[0] > two[0]).all()


def small_ensemble(task_name: str, seed: int = 0) -> EnsembleModel:
    """A random-weight probabilistic ensemble on the task's spaces (3 members, 2 layers of 32)."""
    from pets.config import ModelConfig

    task = TASKS[task_name]
    torch.manual_seed(seed)
    return EnsembleModel(4, 1, ModelConfig(type="PE", ensemble_size=3, hidden_size=32, num_layers=2),
                         obs_preprocess=task.obs_preprocess)


@pytest.mark.parametrize("mode", ["ts_inf", "ts1", "expectation", "ds", "mm"])
def test_the_refinement_gradient_is_the_propagated_return_s_by_finite_differences(mode):
    """Autograd through the planning network (its in-place activations included), the particles'
    deal and the task's reward, against central differences of the same fixed-draw return
    along random directions."""
    task = TASKS["cartpole_pilco"]
    view = small_ensemble("cartpole_pilco").planning_view()
    obs = torch.tensor([0.1, 2.5, -0.3, 0.4])
    returns = fixed_draw_returns(view, task, obs, mode=mode, particles=6, seed=3)
    generator = torch.Generator().manual_seed(1)
    sequences = (torch.rand(2, 5, 1, generator=generator) * 2 - 1).requires_grad_(True)
    returns(sequences).sum().backward()
    assert torch.equal(returns(sequences.detach()), returns(sequences.detach()))  # the draws are fixed
    for _ in range(3):
        direction = torch.randn(2, 5, 1, generator=generator)
        eps = 1e-2
        with torch.no_grad():
            difference = (returns(sequences + eps * direction) - returns(sequences - eps * direction)).sum() / (2 * eps)
        assert (sequences.grad * direction).sum().item() == pytest.approx(difference.item(), rel=2e-2, abs=1e-4)


PEAK = 0.37
PEAKED = Task("peaked", "none", lambda o, a, n: -((n[..., 0] - PEAK) ** 2) * 100)
"""The return is highest with x = 0.37 at every step: a first action of 0.37, then 0."""


def test_refinement_makes_a_coarse_sampled_plan_precise():
    """A small CEM (16 candidates, 2 iterations) ends near the best plan; refinement on top of
    it ends on it, and the agent executes the refined plan (a higher return) and reports so."""
    plans = {}
    for steps in (0, 100):
        cfg = PlannerConfig(optimizer="cem", horizon=4, population=16, elites=4, iterations=2,
                            propagation="ts_inf", particles=1, refine=RefineConfig(steps=steps, lr=0.05))
        agent = MPCAgent(PointMass(), PEAKED, cfg, np.array([-1.0]), np.array([1.0]), torch.Generator().manual_seed(0))
        plans[steps] = agent.plan(np.zeros(1))[:, 0]
        report = agent.episode_report(np.zeros((1, 1)))[0]
        if steps:  # the refined plan was executed, and it predicted more return than the sampled one
            assert report["planner/refined_fraction"] == 1.0 and report["planner/refine_return_gain"] > 0
        else:
            assert report == {}
    best = torch.tensor([PEAK, 0.0, 0.0, 0.0])

    def plan_return(plan):
        return PEAKED.reward_fn(None, None, torch.cumsum(plan, 0)[:, None]).sum().item()
    assert (plans[0] - best).abs().max() > 0.05  # sampling alone: off by more than 0.05
    assert torch.allclose(plans[100], best, atol=5e-3)
    assert plan_return(plans[100]) > plan_return(plans[0])


def test_refinement_does_not_take_a_plan_through_the_constraint(monkeypatch):
    """The return (the position) pulls every plan right, through the wall at 2.5: the refined plans
    cross it, and under the chance constraint they score infeasible and the agent executes a
    safe one (without it, a refined plan runs through)."""
    import pets.control.mpc as mpc

    refined = []

    def recording(*args, **kwargs):
        refined.append(mpc_refine(*args, **kwargs))
        return refined[-1]
    mpc_refine = mpc.refine_sequences
    monkeypatch.setattr(mpc, "refine_sequences", recording)
    positions = {}
    for chance in (False, True):
        cfg = PlannerConfig(optimizer="icem", horizon=5, population=100, elites=10, iterations=3, propagation="ts_inf",
                            particles=1, chance_constraint=chance, refine=RefineConfig(steps=50, lr=0.1))
        agent = MPCAgent(PointMass(), RIGHTWARD, cfg, np.array([-1.0]), np.array([1.0]),
                         torch.Generator().manual_seed(0))
        positions[chance] = torch.cumsum(agent.plan(np.zeros(1))[:, 0], 0)
    assert torch.cumsum(refined[-1][..., 0], 1).max(1).values.min() > WALL  # every refined plan crosses
    assert positions[False].max() > WALL + 2.0
    assert positions[True].max() <= WALL


def test_a_refinement_that_loses_on_the_common_draws_is_not_executed(monkeypatch):
    """With noise (20 particles) the plans are compared on common draws: a "refinement" that
    returns a worse plan (standing still, far from the peak) loses to the sampled plan every
    step, and the report says so (no refined plan run, a negative gain)."""
    import pets.control.mpc as mpc

    monkeypatch.setattr(mpc, "refine_sequences", lambda returns, starts, *a, **k: torch.zeros_like(starts))
    cfg = PlannerConfig(optimizer="cem", horizon=4, population=64, elites=8, iterations=3, propagation="ts_inf",
                        particles=20, refine=RefineConfig(steps=1))
    agent = MPCAgent(NoisyPointMass(), PEAKED, cfg, np.array([-1.0]), np.array([1.0]), torch.Generator().manual_seed(0))
    for _ in range(5):
        plan = agent.plan(np.zeros(1))
        assert plan.abs().max() > 0.2  # the sampled plan, not the zeros
    report = agent.episode_report(np.zeros((1, 1)))[0]
    assert report["planner/refined_fraction"] == 0.0 and report["planner/refine_return_gain"] < 0


def test_refined_planning_is_deterministic_for_a_seed():
    """Same model, same seed: the same refined plans (the refinement's and the comparison's draws
    come from the agent's generator)."""
    task = TASKS["cartpole_pilco"]
    model = small_ensemble("cartpole_pilco")
    cfg = PlannerConfig(optimizer="icem", horizon=6, population=20, elites=4, iterations=2, propagation="ts_inf",
                        particles=6, refine=RefineConfig(steps=3))
    plans = []
    for _ in range(2):
        agent = MPCAgent(model, task, cfg, np.array([-10.0]), np.array([10.0]), torch.Generator().manual_seed(4))
        plans.append(torch.stack([agent.plan(np.array([0.0, 0.3, 0.1, -0.2])) for _ in range(2)]))
    assert torch.equal(plans[0], plans[1])
