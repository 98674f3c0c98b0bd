import torch

from pets.planning.cem import cem_optimize, colored_noise, icem_optimize


def quadratic(target):
    return lambda x: -((x - target) ** 2).sum(dim=(1, 2))


def run_cem(objective, horizon=5, act_dim=2, seed=0, iterations=10):
    lower, upper = -torch.ones(act_dim), torch.ones(act_dim)
    return cem_optimize(objective, torch.zeros(horizon, act_dim), torch.full((horizon, act_dim), 0.5),
                        lower, upper, population=200, elites=20, iterations=iterations,
                        momentum=0.1, generator=torch.Generator().manual_seed(seed))


def test_cem_finds_the_minimum_of_a_quadratic():
    target = torch.linspace(-0.8, 0.8, 10).view(5, 2)
    result = run_cem(quadratic(target))
    torch.testing.assert_close(result.solution, target, atol=0.05, rtol=0)


def test_cem_respects_the_bounds():
    target = torch.full((5, 2), 3.0)  # outside [-1, 1]: the best feasible point is the bound
    samples = []

    def objective(x):
        samples.append(x)
        return quadratic(target)(x)

    result = run_cem(objective)
    assert all(((s >= -1) & (s <= 1)).all() for s in samples)
    assert (result.solution > 0.9).all()


def test_cem_ignores_nan_candidates():
    target = torch.full((5, 2), 0.5)

    def objective(x):
        values = quadratic(target)(x)
        return torch.where(x[:, 0, 0] > 0.6, torch.nan, values)  # a poisoned region

    result = run_cem(objective)
    assert torch.isfinite(result.solution).all()
    torch.testing.assert_close(result.solution, target, atol=0.08, rtol=0)


def test_cem_is_deterministic_given_the_generator():
    target = torch.zeros(5, 2)
    a, b = run_cem(quadratic(target), seed=3), run_cem(quadratic(target), seed=3)
    assert torch.equal(a.solution, b.solution)


def run_icem(objective, seed=0, **kwargs):
    lower, upper = -torch.ones(2), torch.ones(2)
    options = dict(population=200, elites=20, iterations=10, momentum=0.1, noise_beta=0.0,
                   population_decay=1.25, keep_elites=0.3) | kwargs
    return icem_optimize(objective, torch.zeros(5, 2), torch.full((5, 2), 0.5), lower, upper,
                         generator=torch.Generator().manual_seed(seed), **options)


def test_icem_finds_the_minimum_of_a_quadratic():
    target = torch.linspace(-0.8, 0.8, 10).view(5, 2)
    result = run_icem(quadratic(target))
    torch.testing.assert_close(result.solution, target, atol=0.05, rtol=0)
    assert result.elites.shape == (20, 5, 2)


def test_icem_shrinks_the_population_and_keeps_elites():
    sizes, seen = [], []

    def objective(x):
        sizes.append(len(x))
        seen.append(x)
        return quadratic(torch.zeros(5, 2))(x)

    previous = torch.full((20, 5, 2), 0.123)
    run_icem(objective, iterations=4, previous_elites=previous)
    kept = 6  # 30% of 20 elites
    assert sizes == [200 + kept, 160 + kept, 128 + kept, 102 + kept + 1]
    # The previous step's elites are evaluated in the first iteration; the mean in the last.
    assert (seen[0][-kept:] == 0.123).all()


def test_icem_executes_the_best_sequence_seen():
    values = {}

    def objective(x):
        v = quadratic(torch.full((5, 2), 0.3))(x)
        for candidate, value in zip(x, v):
            values[value.item()] = candidate
        return v

    result = run_icem(objective, iterations=3)
    assert result.best_value == max(values)
    assert torch.equal(result.solution, values[result.best_value])


def test_cem_stops_early_once_the_distribution_collapses():
    calls = []

    def objective(x):
        calls.append(1)
        return quadratic(torch.zeros(5, 2))(x)

    lower, upper = -torch.ones(2), torch.ones(2)
    cem_optimize(objective, torch.zeros(5, 2), torch.full((5, 2), 1e-4), lower, upper, population=50,
                 elites=5, iterations=10, momentum=0.1, generator=torch.Generator().manual_seed(0), min_std=1e-3)
    assert len(calls) == 1


def test_colored_noise_has_unit_variance_and_the_asked_smoothness():
    generator = torch.Generator().manual_seed(0)
    lag_one = []
    for beta in (0.0, 1.0, 2.0):
        for horizon in (20, 25):
            noise = colored_noise(beta, (20_000, horizon, 2), generator)
            assert noise.shape == (20_000, horizon, 2)
            assert abs(noise.var().item() - 1.0) < 0.02
        lag_one.append((noise[:, 1:] * noise[:, :-1]).mean().item())
    assert abs(lag_one[0]) < 0.02 and lag_one[0] < lag_one[1] < lag_one[2]
