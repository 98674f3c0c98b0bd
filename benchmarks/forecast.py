"""Forecasting far past the training window: the experiment of Saemundsson et al. (AISTATS 2020).

    python benchmarks/forecast.py --seeds 0 1 2 --observations 150 750

An ideal pendulum (q'' = -(g/l) sin q) and a spring-mass system (q'' = -(k/m) q) are simulated
accurately (RK4, 100 substeps per observation period h = 0.1 s) and observed as (q, q_dot) with
Gaussian noise. Each model learns the one-step map from the first N noisy observations (full
batch, one-step squared error), then forecasts open loop from the true start state for 10 N
steps (ten times the training span). Per model x system x N it reports the RMSE of the
forecast over time (over seeds and both coordinates) and the true energy of the predicted
states, relative to the true (conserved) energy (its maximum over the forecast, and its mean over the
last tenth, where drift would show), beside the exact map's own training loss on the same data.

The models (each a ``[members, in, out]`` ensemble with one member per seed; the seeds differ in
the noise and the initial weights):
- residual MLP: ``x_next = x + f(x)`` (an Euler-like step of a free vector field);
- HNN (Greydanus et al., 2019): a learned ``H(q, q_dot)``, dynamics ``(dH/dq_dot, -dH/dq)``,
  integrated over the same step h by one RK4 step;
- VIN: ``pets.models.vin.VerletVIN`` (learned potential and constant mass, velocity Verlet).
All MLPs have the same hidden sizes and tanh activations.

Writes ``OUT/forecast.json`` (every curve) and, with matplotlib, ``OUT/forecast.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.models.gaussian_mlp import GaussianEnsemble  # noqa: E402
from pets.models.vin import VerletVIN, scalar_gradient  # noqa: E402

H = 0.1  # s, the observation period


@dataclass(frozen=True)
class System:
    """One degree of freedom with unit mass: q'' = -dU/dq."""
    gradient: Callable[[np.ndarray], np.ndarray]
    potential: Callable[[np.ndarray], np.ndarray]
    start: tuple[float, float]
    """(q, q_dot) at t = 0."""

    def energy(self, state: np.ndarray) -> np.ndarray:
        """state ``[..., 2]`` -> ``[...]``: q_dot^2 / 2 + U(q)."""
        return 0.5 * state[..., 1] ** 2 + self.potential(state[..., 0])


GRAVITY_OVER_LENGTH, SPRING_OVER_MASS = 9.81, 4.0  # 1/s^2
SYSTEMS = {
    "pendulum": System(lambda q: GRAVITY_OVER_LENGTH * np.sin(q), lambda q: GRAVITY_OVER_LENGTH * (1 - np.cos(q)),
                       (1.5, 0.0)),
    "spring": System(lambda q: SPRING_OVER_MASS * q, lambda q: 0.5 * SPRING_OVER_MASS * q**2, (1.0, 0.0)),
}


def simulate(system: System, steps: int) -> np.ndarray:
    """The true trajectory at the observation times ``[steps + 1, 2]`` (float64)."""
    out = [np.array([system.start], dtype=np.float64)]
    for _ in range(steps):
        out.append(true_step(system, out[-1]))
    return np.concatenate(out)


def rk4(rate: Callable, state, dt: float, steps: int):
    """``steps`` classical Runge-Kutta steps of ``d state / dt = rate(state)`` (arrays or tensors)."""
    for _ in range(steps):
        k1 = rate(state)
        k2 = rate(state + dt / 2 * k1)
        k3 = rate(state + dt / 2 * k2)
        k4 = rate(state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return state


def true_step(system: System, states: np.ndarray, substeps: int = 100) -> np.ndarray:
    """The exact one-step map (RK4 substeps) applied to each state ``[N, 2]``."""
    def rate(state):
        return np.stack([state[:, 1], -system.gradient(state[:, 0])], axis=1)

    return rk4(rate, states, H / substeps, substeps)


def mlp(members: int, in_dim: int, out_dim: int, hidden: int) -> GaussianEnsemble:
    return GaussianEnsemble(members, in_dim, out_dim, hidden, 2, "tanh", probabilistic=False,
                            learn_logvar_bounds=False)


class ResidualMLP(nn.Module):
    def __init__(self, members: int, hidden: int):
        super().__init__()
        self.f = mlp(members, 2, 2, hidden)

    def forward(self, x: Tensor) -> Tensor:
        """x ``[members, N, 2]`` -> next ``[members, N, 2]``."""
        return x + self.f(x)[0]


class HamiltonianNN(nn.Module):
    def __init__(self, members: int, hidden: int):
        super().__init__()
        self.hamiltonian = mlp(members, 2, 1, hidden)

    def vector_field(self, x: Tensor) -> Tensor:
        """The symplectic gradient ``(dH/dp, -dH/dq)`` ``[members, N, 2]``."""
        gradient = scalar_gradient(lambda state: self.hamiltonian(state)[0], x)
        return torch.stack([gradient[..., 1], -gradient[..., 0]], dim=-1)

    def forward(self, x: Tensor) -> Tensor:
        k1 = self.vector_field(x)
        k2 = self.vector_field(x + H / 2 * k1)
        k3 = self.vector_field(x + H / 2 * k2)
        k4 = self.vector_field(x + H * k3)
        return x + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class VIN(nn.Module):
    def __init__(self, members: int, hidden: int):
        super().__init__()
        self.integrator = VerletVIN(members, 1, H, hidden_size=hidden, num_layers=2, activation="tanh")

    def forward(self, x: Tensor) -> Tensor:
        q_next, v_next = self.integrator(x[..., :1], x[..., 1:])
        return torch.cat([q_next, v_next], dim=-1)


MODELS = {"residual MLP": ResidualMLP, "HNN": HamiltonianNN, "VIN": VIN}


def train(model: nn.Module, observed: Tensor, iterations: int, lr: float) -> float:
    """observed ``[members, N, 2]`` (one noisy trajectory per member); one-step squared error,
    full batch, Adam. Returns the final training loss per member and coordinate."""
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    inputs, targets = observed[:, :-1], observed[:, 1:]
    for _ in range(iterations):
        loss = ((model(inputs) - targets) ** 2).mean(dim=(1, 2)).sum()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return loss.item() / len(observed)


@torch.no_grad()
def forecast(model: nn.Module, start: Tensor, steps: int) -> Tensor:
    """start ``[members, 1, 2]`` -> ``[steps + 1, members, 2]``."""
    states = [start]
    for _ in range(steps):
        states.append(model(states[-1]))
    return torch.cat(states, dim=1).transpose(0, 1)


def run(system_name: str, n: int, seeds: list[int], noise: float, iterations: int, lr: float,
        hidden: int) -> dict:
    system = SYSTEMS[system_name]
    steps = 10 * n
    truth = simulate(system, steps)
    true_energy = system.energy(truth[0])
    observed = [truth[:n] + noise * np.random.default_rng([seed, n]).standard_normal((n, 2)) for seed in seeds]
    # The training loss of the exact map: the floor below which a model fits the noise.
    oracle = float(np.mean([((true_step(system, x[:-1]) - x[1:]) ** 2).mean() for x in observed]))
    result = {"system": system_name, "observations": n, "forecast_steps": steps, "oracle_train_loss": oracle,
              "models": {}}
    for name, model_class in MODELS.items():
        torch.manual_seed(seeds[0] * 1000 + n)
        model = model_class(len(seeds), hidden).double()
        started = time.perf_counter()
        loss = train(model, torch.as_tensor(np.stack(observed)), iterations, lr)
        trained = time.perf_counter() - started
        start = torch.as_tensor(truth[0]).expand(len(seeds), 1, 2).clone()
        predicted = forecast(model, start, steps).numpy()  # [steps + 1, seeds, 2]
        error = predicted - truth[:, None]
        rmse = np.sqrt((error**2).mean(axis=(1, 2)))
        energy_error = np.abs(system.energy(predicted) - true_energy) / true_energy  # [steps + 1, seeds]
        tail = slice(steps - steps // 10, steps + 1)
        result["models"][name] = {
            "train_loss": loss, "train_seconds": trained, "forecast_seconds": time.perf_counter() - started - trained,
            "rmse_end": float(rmse[tail].mean()), "rmse_over_time": rmse.tolist(),
            "max_rel_energy_error": float(energy_error.max(axis=0).mean()),
            "rel_energy_error_end": float(energy_error[tail].mean()),
            "rel_energy_error_over_time": energy_error.mean(axis=1).tolist(),
            "finite": bool(np.isfinite(predicted).all())}
        print(f"  {system_name:8s} N={n:4d} {name:13s} loss {loss:.2e} rmse_end {rmse[tail].mean():.3f} "
              f"max energy err {energy_error.max(axis=0).mean():.3f} ({trained:.0f} s)", flush=True)
    return result


def plot(results: list[dict], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot")
        return
    fig, axes = plt.subplots(2, len(results), figsize=(4 * len(results), 6), squeeze=False)
    for column, result in enumerate(results):
        time_axis = np.arange(result["forecast_steps"] + 1) * H
        for name, curves in result["models"].items():
            axes[0, column].plot(time_axis, curves["rmse_over_time"], label=name, linewidth=0.8)
            axes[1, column].plot(time_axis, np.maximum(curves["rel_energy_error_over_time"], 1e-6), label=name,
                                 linewidth=0.8)
        training_end = (result["observations"] - 1) * H
        for row in range(2):
            axes[row, column].axvline(training_end, color="grey", linestyle=":", linewidth=0.8)
            axes[row, column].set_yscale("log")
            axes[row, column].set_xlabel("time (s)")
        axes[0, column].set_title(f"{result['system']}, {result['observations']} observations")
    axes[0, 0].set_ylabel("forecast RMSE")
    axes[1, 0].set_ylabel("|E - E_true| / E_true")
    axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"plot: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--observations", type=int, nargs="+", default=[150, 750])
    parser.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=list(SYSTEMS))
    parser.add_argument("--noise", type=float, default=0.05, help="observation noise std (rad, rad/s; m, m/s)")
    parser.add_argument("--iterations", type=int, default=1500, help="full-batch Adam steps")
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "forecast")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    results = [run(system, n, args.seeds, args.noise, args.iterations, args.lr, args.hidden)
               for system in args.systems for n in args.observations]
    print("\n| system | observations | model | forecast RMSE, last 10% | max rel. energy error | "
          "mean rel. energy error, last 10% | train loss (exact map's) |")
    print("|---|---:|---|---:|---:|---:|---:|")
    for result in results:
        for name, row in result["models"].items():
            print(f"| {result['system']} | {result['observations']} | {name} | {row['rmse_end']:.3f} | "
                  f"{row['max_rel_energy_error']:.3f} | {row['rel_energy_error_end']:.3f} | "
                  f"{row['train_loss']:.2e} ({result['oracle_train_loss']:.2e}) |")
    config = {key: (str(value) if isinstance(value, Path) else value) for key, value in vars(args).items()}
    (args.out / "forecast.json").write_text(json.dumps({"config": config, "h": H, "results": results}))
    plot(results, args.out / "forecast.png")
    if any(not row["finite"] for result in results for row in result["models"].values()):
        print("note: some forecasts left the finite numbers (their RMSE is nan/inf)")


if __name__ == "__main__":
    main()
