"""Propagation on a model whose members are known constants: member b adds ``offsets[b]``."""

import math

import torch

from pets.config import ModelConfig
from pets.models.ensemble import EnsembleModel
from pets.planning.propagation import rollout_returns
from pets.tasks import Task

OFFSETS = torch.tensor([1.0, 10.0, 100.0, 1000.0])


def constant_model(offsets=OFFSETS, probabilistic=False) -> EnsembleModel:
    cfg = ModelConfig(type="PE" if probabilistic else "DE", ensemble_size=len(offsets),
                      hidden_size=4, num_layers=1)
    model = EnsembleModel(1, 1, cfg)
    with torch.no_grad():
        model.ensemble.head.weight.zero_()
        model.ensemble.head.bias.zero_()
        model.ensemble.head.bias[:, 0, 0] = offsets
    return model


def step_reward(obs, action, next_obs):
    """The change of the single state variable: the return is the total displacement."""
    return (next_obs - obs)[..., 0]


TASK = Task("constant", "none", step_reward)


def per_particle_returns(mode, model=None, horizon=6, particles=1, pop=400, seed=0):
    model = model or constant_model()
    actions = torch.zeros(pop, horizon, 1)
    generator = torch.Generator().manual_seed(seed)
    return rollout_returns(model.planning_view(), TASK, torch.zeros(1), actions, mode=mode, particles=particles,
                           generator=generator)


def test_ts_inf_keeps_each_particle_on_one_member():
    horizon = 6
    returns = per_particle_returns("ts_inf", horizon=horizon)
    # Every particle moved by the same member each step: its return is horizon * offset.
    allowed = horizon * OFFSETS
    assert torch.isclose(returns[:, None], allowed[None]).any(1).all()
    # Particles are spread evenly over the members.
    counts = torch.isclose(returns[:, None], allowed[None]).sum(0)
    assert counts.tolist() == [100, 100, 100, 100]


def test_ts1_redraws_the_member_every_step():
    horizon = 6
    returns = per_particle_returns("ts1", horizon=horizon)
    allowed = horizon * OFFSETS
    single_member = torch.isclose(returns[:, None], allowed[None]).any(1)
    # With 4 members and 6 steps a particle stays on one member with probability 4 / 4^6.
    assert single_member.float().mean() < 0.02
    # Each step every member moves a quarter of the particles: the total displacement is fixed.
    assert math.isclose(returns.sum().item(), horizon * 100 * OFFSETS.sum().item(), rel_tol=1e-6)


def test_expectation_moves_by_the_ensemble_mean():
    returns = per_particle_returns("expectation", horizon=5, pop=3)
    torch.testing.assert_close(returns, torch.full((3,), 5 * OFFSETS.mean().item()))


def test_returns_are_averaged_over_particles():
    # Two particles per candidate, TS-inf; each candidate's return is the mean of its two.
    returns = per_particle_returns("ts_inf", horizon=1, particles=2, pop=200)
    pairs = (OFFSETS[:, None] + OFFSETS[None]) / 2
    assert torch.isclose(returns[:, None, None], pairs[None]).flatten(1).any(1).all()


def test_probabilistic_members_add_noise_with_their_variance():
    model = constant_model(torch.zeros(4), probabilistic=True)
    with torch.no_grad():  # raw log-variance log(0.25): std 0.5 after the (loose) soft bounds
        model.ensemble.head.bias[:, 0, 1] = math.log(0.25)
        model.ensemble.max_logvar.fill_(5.0)
        model.ensemble.min_logvar.fill_(-20.0)
    returns = per_particle_returns("ts_inf", model=model, horizon=1, pop=4000)
    assert abs(returns.mean().item()) < 0.05
    assert abs(returns.std().item() - 0.5) < 0.05


def test_non_finite_returns_rank_worst():
    offsets = torch.tensor([1.0, float("nan"), 1.0, 1.0])
    returns = per_particle_returns("ts_inf", model=constant_model(offsets), horizon=3)
    assert (returns == -math.inf).sum() == 100
    assert torch.isfinite(returns[returns != -math.inf]).all()


def test_rewards_after_termination_do_not_count():
    def terminate_past_two(obs, action, next_obs):
        return next_obs[..., 0] >= 2.0

    task = Task("terminating", "none", step_reward, terminate_past_two)
    model = constant_model(torch.ones(4))
    returns = rollout_returns(model.planning_view(), task, torch.zeros(1), torch.zeros(8, 5, 1), mode="ts_inf",
                              particles=4, generator=torch.Generator().manual_seed(0))
    # Steps reach 1, 2 (terminal, counted), then nothing more.
    torch.testing.assert_close(returns, torch.full((8,), 2.0))


def test_static_observation_entries_stay_fixed():
    """A goal entry is not predicted: the model has one output less and planning keeps it."""
    cfg = ModelConfig(type="DE", ensemble_size=2, hidden_size=4, num_layers=1)
    model = EnsembleModel(2, 1, cfg, static_obs=(1,))
    assert model.ensemble.out_dim == 1
    with torch.no_grad():
        model.ensemble.head.weight.zero_()
        model.ensemble.head.bias.fill_(1.0)  # entry 0 moves by 1 per step

    def reward(obs, action, next_obs):
        return next_obs[..., 0] * 0 + next_obs[..., 1]  # the (static) goal entry

    task = Task("goal", "none", reward)
    for mode in ("ts_inf", "ts1", "expectation", "ds", "mm"):
        returns = rollout_returns(model.planning_view(), task, torch.tensor([0.0, 7.0]), torch.zeros(4, 3, 1),
                                  mode=mode, particles=2, generator=torch.Generator().manual_seed(0))
        torch.testing.assert_close(returns, torch.full((4,), 21.0))
    moving = Task("moving", "none", step_reward)
    moved = rollout_returns(model.planning_view(), moving, torch.tensor([0.0, 7.0]), torch.zeros(4, 3, 1),
                            mode="ts_inf", particles=2, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(moved, torch.full((4,), 3.0))


def test_distribution_sampling_draws_each_step_from_the_members_mixture():
    # Members add 1, 10, 100, 1000 plus N(0, 0.5^2) noise. One step of DS from one state: the
    # draws must follow the equal mixture, each particle picking its member independently.
    model = constant_model(probabilistic=True)
    with torch.no_grad():
        model.ensemble.head.bias[:, 0, 1] = math.log(0.25)
        model.ensemble.max_logvar.fill_(5.0)
        model.ensemble.min_logvar.fill_(-20.0)
    draws = per_particle_returns("ds", model=model, horizon=1, pop=8000)
    nearest = (draws[:, None] - OFFSETS[None]).abs().argmin(1)
    shares = torch.bincount(nearest, minlength=4).float() / len(draws)
    torch.testing.assert_close(shares, torch.full((4,), 0.25), atol=0.02, rtol=0)  # binomial sd 0.005
    counts = torch.bincount(nearest, minlength=4)
    assert counts.tolist() != [2000] * 4  # independent draws, not TS's even deal
    residual = draws - OFFSETS[nearest]
    assert abs(residual.std().item() - 0.5) < 0.03  # each member's own noise on top
    # Over a horizon the member is redrawn every step (as the mixture is at every step).
    returns = per_particle_returns("ds", horizon=6)
    single_member = torch.isclose(returns[:, None], 6 * OFFSETS[None]).any(1)
    assert single_member.float().mean() < 0.02


def test_distribution_sampling_evaluates_every_member_on_every_particle():
    calls = []
    view = constant_model().planning_view()
    original = view.distribution

    class Spy:
        def __getattr__(self, name):
            return getattr(view, name)

        def distribution(self, obs, action):
            calls.append(torch.cat([obs, action], -1).shape)
            return original(obs, action)

    rollout_returns(Spy(), TASK, torch.zeros(1), torch.zeros(3, 2, 1), mode="ds", particles=5,
                    generator=torch.Generator().manual_seed(0))
    assert calls == [torch.Size([4, 15, 2])] * 2  # [members, pop * particles, in] per step


def test_moment_matching_preserves_the_first_two_moments_per_candidate():
    from pets.planning.propagation import match_moments

    generator = torch.Generator().manual_seed(0)
    particles = torch.randn(7, 5, 3, generator=generator) * torch.tensor([1.0, 10.0, 0.1]) + 4.0
    particles[:, :, 2] = 2.5  # a dimension all particles agree on (a goal) stays put
    matched = match_moments(particles, generator)
    torch.testing.assert_close(matched.mean(1), particles.mean(1), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(matched.var(1, unbiased=False), particles.var(1, unbiased=False), atol=1e-4,
                               rtol=1e-4)
    assert not torch.allclose(matched, particles)  # fresh particles, not the old ones
    torch.testing.assert_close(matched[:, :, 2], particles[:, :, 2])


def test_moment_matching_turns_a_two_point_mixture_into_one_gaussian():
    # Two members, +1 and -1 per step, no noise. With DS every particle stays on the integers;
    # MM refits one Gaussian (mean ~0, variance ~t) after every step, so its particles leave
    # them. A reward of cos(2 pi x) tells the two apart: 1 per step on the integers, about
    # exp(-2 pi^2 t) ~ 0 for the Gaussian.
    model = constant_model(torch.tensor([1.0, -1.0]))
    task = Task("lattice", "none", lambda obs, action, next_obs: torch.cos(2 * math.pi * next_obs[..., 0]))
    kwargs = dict(particles=500, generator=torch.Generator().manual_seed(0))
    ds = rollout_returns(model.planning_view(), task, torch.zeros(1), torch.zeros(4, 3, 1), mode="ds", **kwargs)
    mm = rollout_returns(model.planning_view(), task, torch.zeros(1), torch.zeros(4, 3, 1), mode="mm", **kwargs)
    torch.testing.assert_close(ds, torch.full((4,), 3.0))
    assert (mm.abs() < 0.2).all()
