"""MPPI (pets/mppi.py): the update against a loop, the smoothing against numpy's polynomial fit,
bounds, determinism, and a planning run on the learned model."""

from pathlib import Path

import numpy as np
import torch

import train
from pets.planning.mppi import mppi_optimize, savgol_smooth

DEBUG = str(Path(__file__).parents[1] / "configs" / "debug.yaml")


def quadratic(target):
    return lambda x: -((x - target) ** 2).sum(dim=(1, 2))


def run_mppi(objective, seed=0, iterations=40, temperature=0.1, window=1, population=1000):
    return mppi_optimize(objective, torch.zeros(5, 2), -torch.ones(2), torch.ones(2), population=population,
                         iterations=iterations, temperature=temperature, noise_std=torch.full((2,), 0.3),
                         smoothing_window=window, smoothing_order=2, generator=torch.Generator().manual_seed(seed))


def test_one_update_is_the_softmax_weighted_mean_of_the_samples():
    """One iteration, no smoothing, recomputed sample by sample from the same draws."""
    nominal, temperature = torch.full((4, 1), 0.2), 0.7
    seen = []

    def objective(x):
        seen.append(x.clone())
        return -(x**2).sum(dim=(1, 2))

    result = mppi_optimize(objective, nominal, -torch.ones(1), torch.ones(1), population=50, iterations=1,
                           temperature=temperature, noise_std=torch.full((1,), 0.5), smoothing_window=1,
                           smoothing_order=0, generator=torch.Generator().manual_seed(3))
    samples = seen[0].double()
    returns = [-(sample**2).sum().item() for sample in samples]
    best = max(returns)
    weights = [np.exp((r - best) / temperature) for r in returns]
    expected = sum(w * sample for w, sample in zip(weights, samples)) / sum(weights)
    torch.testing.assert_close(result.double(), expected, atol=1e-6, rtol=0)


def test_smoothing_equals_a_local_polynomial_fit():
    """Interior points: the value at the centre of a degree-2 least-squares fit over 5 points."""
    sequence = torch.randn(12, 2, generator=torch.Generator().manual_seed(0))
    smoothed = savgol_smooth(sequence, 5, 2)
    for t in range(2, 10):
        for dim in range(2):
            coefficients = np.polyfit(np.arange(-2, 3), sequence[t - 2:t + 3, dim].numpy(), 2)
            assert abs(np.polyval(coefficients, 0.0) - smoothed[t, dim].item()) < 1e-5
    # A quadratic in time passes through unchanged (in the interior; the ends are padded).
    ramp = torch.arange(12.0).view(-1, 1) ** 2 / 10
    torch.testing.assert_close(savgol_smooth(ramp, 5, 2)[2:-2], ramp[2:-2], atol=1e-5, rtol=0)
    assert torch.equal(savgol_smooth(sequence, 1, 0), sequence)


def test_mppi_finds_the_maximum_of_a_quadratic():
    """Within the jitter of a sampled update: 0.024-0.060 over seeds 0-5 at these settings."""
    target = torch.linspace(-0.8, 0.8, 10).view(5, 2)
    torch.testing.assert_close(run_mppi(quadratic(target)), target, atol=0.08, rtol=0)


def test_mppi_respects_the_bounds_and_skips_nan():
    samples = []

    def objective(x):
        samples.append(x)
        values = quadratic(torch.full((5, 2), 3.0))(x)
        return torch.where(x[:, 0, 0] < -0.5, torch.nan, values)

    result = run_mppi(objective, window=5)
    assert all(((s >= -1) & (s <= 1)).all() for s in samples)
    assert ((result >= -1) & (result <= 1)).all()  # smoothing overshoots a sequence at the bound
    assert torch.isfinite(result).all() and (result > 0.85).all()


def test_mppi_is_deterministic_given_the_generator():
    target = torch.full((5, 2), 0.3)
    assert torch.equal(run_mppi(quadratic(target), seed=4), run_mppi(quadratic(target), seed=4))
    assert not torch.equal(run_mppi(quadratic(target), seed=4), run_mppi(quadratic(target), seed=5))


def test_train_runs_with_mppi(tmp_path):
    code = train.main(["--config", DEBUG, f"run_dir={tmp_path}", "planner.optimizer=mppi", "video_every=0",
                       "progress=false", "tensorboard=false"])
    assert code == 0
    (run_dir,) = tmp_path.iterdir()
    assert len((run_dir / "trials.jsonl").read_text().splitlines()) == 3
