"""Planning speed: milliseconds per control step against the machine's own matmul peak.

    python benchmarks/planning_speed.py [--cases cartpole cartpole_paper halfcheetah halfcheetah_cpu]

Cases: ``cartpole`` (configs/cartpole.yaml, the default), ``cartpole_paper``,
``halfcheetah`` (configs/halfcheetah_paper.yaml: Chua et al.'s shapes, 18-D observation,
6-D action, 5 members of 4x200, population 500, horizon 30, 20 particles, 5 iterations) and
``halfcheetah_cpu`` (configs/halfcheetah.yaml, the smaller planner sized for a CPU).

In one process: measures the dense matmul peak (fp32 and bf16), then for each case and
variant plans from a fixed state with a fixed (randomly initialised) model and reports the
median milliseconds per control step, the model FLOPs per step (counted from the candidates
actually evaluated), the achieved GFLOP/s and its fraction of the peak for the precision in
use, and (from torch.profiler) the share of time spent outside matmul kernels and the FLOP
rate inside them. The ``baseline`` variant is the same planner written plainly: fp32, eager,
plain CEM, the normaliser and elite slicing applied at every model call, noise and rewards
per step. Every speed-up is its ratio to that baseline, measured side by side.
Writes the raw numbers to ``benchmarks/out/planning_speed.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pets.config import Config, load_config  # noqa: E402
from pets.control.mpc import MPCAgent, native_bfloat16  # noqa: E402
from pets.models.ensemble import EnsembleModel  # noqa: E402
from pets.planning.cem import cem_optimize  # noqa: E402
from pets.tasks import Task, get_task  # noqa: E402

MATMUL_OPS = {"aten::baddbmm", "aten::bmm", "aten::mm", "aten::addmm", "aten::matmul"}


# --- the machine's matmul peak -------------------------------------------------------------
def matmul_peak(dtype: torch.dtype, device: torch.device, sizes=(1024, 2048, 3072), reps: int = 5) -> float:
    """Best dense square matmul rate in GFLOP/s."""
    best = 0.0
    for n in sizes:
        a = torch.randn(n, n, device=device).to(dtype)
        b = torch.randn(n, n, device=device).to(dtype)
        for _ in range(2):
            a @ b
        _sync(device)
        start = time.perf_counter()
        for _ in range(reps):
            a @ b
        _sync(device)
        best = max(best, 2 * n**3 * reps / (time.perf_counter() - start) / 1e9)
    return best


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


# --- cases --------------------------------------------------------------------------------
def case_config(case: str) -> tuple[Config, Task, int, int]:
    """(config, task, obs_dim, act_dim) of a case: a config file's planner and model shapes."""
    files = {"cartpole": "cartpole.yaml", "cartpole_paper": "cartpole_paper.yaml",
             "halfcheetah": "halfcheetah_paper.yaml", "halfcheetah_cpu": "halfcheetah.yaml"}
    cfg = load_config(ROOT / "configs" / files[case])
    dims = (4, 1) if cfg.task == "cartpole_swingup" else (18, 6)
    return cfg, get_task(cfg.task), *dims


VARIANTS = {
    # name: planner overrides on top of the case's config (None: the plain baseline)
    "baseline": None,
    "cem fp32": {"optimizer": "cem", "precision": "float32"},
    "cem bf16": {"optimizer": "cem", "precision": "bfloat16"},
    "icem fp32": {"optimizer": "icem", "precision": "float32"},
    "icem bf16": {"optimizer": "icem", "precision": "bfloat16"},
    "icem bf16 early-exit": {"optimizer": "icem", "precision": "bfloat16", "min_std": 0.05},
    "mppi fp32": {"optimizer": "mppi", "precision": "float32"},
    "mppi bf16": {"optimizer": "mppi", "precision": "bfloat16"},
}


# --- the plain baseline ---------------------------------------------------------------------
def plain_ts_returns(model: EnsembleModel, task: Task, obs: torch.Tensor, actions: torch.Tensor,
                     particles: int, generator: torch.Generator) -> torch.Tensor:
    """TS-inf written the obvious way: per step, normalise, run the elites through the full
    model module, draw noise, compute the reward."""
    pop, horizon, act_dim = actions.shape
    members = model.elites
    rows = pop * particles
    per_member = rows // len(members)
    assignment = torch.randperm(rows, generator=generator)
    candidate = assignment // particles
    state = obs.expand(len(members), per_member, -1)
    returns = torch.zeros(len(members), per_member)
    for t in range(horizon):
        action = actions[candidate, t].view(len(members), per_member, act_dim)
        mean, logvar = model.predict_delta(state, action, members)
        noise = torch.randn(mean.shape, generator=generator)
        next_state = state + mean + torch.exp(0.5 * logvar) * noise
        returns += task.reward_fn(state, action, next_state)
        state = next_state
    flat = torch.empty(rows)
    flat[assignment] = returns.reshape(rows)
    return torch.nan_to_num(flat.view(pop, particles).mean(1), nan=-torch.inf)


class PlainAgent:
    def __init__(self, model, task, cfg, lower, upper, generator):
        self.model, self.task, self.cfg, self.generator = model, task, cfg, generator
        self.lower, self.upper = torch.as_tensor(lower).float(), torch.as_tensor(upper).float()
        self.std = ((self.upper - self.lower) / 4).expand(cfg.horizon, -1)
        self.mean = ((self.upper + self.lower) / 2).expand(cfg.horizon, -1).clone()
        self.candidates_evaluated = 0

    @torch.no_grad()
    def act(self, obs):
        state = torch.as_tensor(obs, dtype=torch.float32)
        cfg = self.cfg

        def objective(candidates):
            self.candidates_evaluated += len(candidates)
            return plain_ts_returns(self.model, self.task, state, candidates, cfg.particles, self.generator)

        result = cem_optimize(objective,
                              self.mean, self.std, self.lower, self.upper, population=cfg.population,
                              elites=cfg.elites, iterations=cfg.iterations, momentum=cfg.momentum,
                              generator=self.generator)
        self.mean = torch.cat([result.solution[1:], result.solution[-1:]])
        return result.solution[0].numpy()


# --- measurement ------------------------------------------------------------------------------
def flops_per_row(model: EnsembleModel) -> int:
    layers = [*model.ensemble.hidden, model.ensemble.head]
    return sum(2 * layer.weight.shape[1] * layer.weight.shape[2] for layer in layers)


def measure(case: str, variant: str, seconds: float, warmup: int, profile_steps: int) -> dict:
    cfg, task, obs_dim, act_dim = case_config(case)
    overrides = VARIANTS[variant]
    planner_cfg = cfg.planner if overrides is None else dataclasses.replace(cfg.planner, **overrides)
    torch.manual_seed(0)
    model = EnsembleModel(obs_dim, act_dim, cfg.model, task.obs_preprocess)
    model.eval()
    lower, upper = -np.ones(act_dim), np.ones(act_dim)
    generator = torch.Generator().manual_seed(0)
    agent = (PlainAgent if overrides is None else MPCAgent)(model, task, planner_cfg, lower, upper, generator)
    obs = np.zeros(obs_dim)
    for _ in range(warmup):
        agent.act(obs)
    agent.candidates_evaluated = 0
    times = []
    budget_start = time.perf_counter()
    while len(times) < 3 or (time.perf_counter() - budget_start < seconds and len(times) < 200):
        start = time.perf_counter()
        agent.act(obs)
        times.append(time.perf_counter() - start)
    steps = len(times)
    candidates_per_step = agent.candidates_evaluated / steps
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(profile_steps):
            agent.act(obs)
    particles = 1 if planner_cfg.propagation == "expectation" else planner_cfg.particles
    rows_per_candidate_step = particles * (model.cfg.elites if planner_cfg.propagation == "expectation" else 1)
    flops = candidates_per_step * planner_cfg.horizon * rows_per_candidate_step * flops_per_row(model)
    events = prof.key_averages()
    total_us = sum(e.self_cpu_time_total for e in events)
    matmul_us = sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS)
    ms = float(np.median(times) * 1e3)
    precision = planner_cfg.precision if overrides is not None else "float32"
    return {"case": case, "variant": variant, "precision": precision, "optimizer": planner_cfg.optimizer,
            "steps_timed": steps, "ms_per_step": ms, "ms_p90": float(np.percentile(times, 90) * 1e3),
            "gflop_per_step": flops / 1e9, "achieved_gflops": flops / 1e9 / (ms / 1e3),
            "share_outside_matmul": 1 - matmul_us / total_us if total_us else float("nan"),
            "matmul_gflops_in_kernels": (flops * profile_steps / 1e9) / (matmul_us / 1e6) if matmul_us else None}


def percent(value: float | None, width: int) -> str:
    """A share as a right-aligned percentage, ``-`` where there is none."""
    return f"{'-':>{width}} " if value is None else f"{100 * value:>{width}.0f}%"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", nargs="+", default=["cartpole", "cartpole_paper", "halfcheetah", "halfcheetah_cpu"])
    parser.add_argument("--variants", nargs="+", default=None, choices=list(VARIANTS),
                        help="default: all (the bf16 ones only where the CPU has native bf16)")
    parser.add_argument("--seconds", type=float, default=8.0, help="timing budget per variant")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--profile-steps", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "planning_speed.json"))
    args = parser.parse_args()

    device = torch.device("cpu")
    native = native_bfloat16(device)
    # Where the CPU emulates bf16 (AVX2 and older) its matmuls run at well under 1 GFLOP/s: the
    # peak is taken at one small size, and the bf16 variants are left out (minutes per step).
    peak = {"float32": matmul_peak(torch.float32, device),
            "bfloat16": matmul_peak(torch.bfloat16, device, **({} if native else {"sizes": (256,), "reps": 2}))}
    print(f"matmul peak on {platform.processor() or platform.machine()}, {torch.get_num_threads()} threads: "
          f"fp32 {peak['float32']:.0f} GFLOP/s, bf16 {peak['bfloat16']:.1f} GFLOP/s")
    variants = args.variants or list(VARIANTS)
    if not native and not args.variants:
        variants = [v for v in variants if v == "baseline" or VARIANTS[v].get("precision") != "bfloat16"]
        print(f"bf16 variants left out (name them in --variants to time them anyway): this CPU has no native "
              f"bf16 matmul ({torch.backends.cpu.get_cpu_capability()}); planner.precision=auto plans in float32 here")
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    header = (f"{'case':<15} {'variant':<21} {'ms/step':>9} {'x base':>7} {'GFLOP/step':>10} {'GFLOP/s':>8} "
              f"{'% peak':>7} {'% peak in mm':>12} {'outside mm':>10}")
    print(header)
    for case in args.cases:
        baseline_ms = None
        for variant in variants:
            row = measure(case, variant, args.seconds, args.warmup, args.profile_steps)
            if variant == "baseline":
                baseline_ms = row["ms_per_step"]
            row["speedup_vs_baseline"] = baseline_ms / row["ms_per_step"] if baseline_ms else None
            row["fraction_of_peak"] = row["achieved_gflops"] / peak[row["precision"]]
            kernel = row["matmul_gflops_in_kernels"]
            row["kernel_fraction_of_peak"] = kernel / peak[row["precision"]] if kernel else None
            if row["precision"] == "bfloat16" and not native:
                # Emulated bf16 matmuls are not profiled as matmul ops, and the bf16 peak is a
                # small-size figure: the shares against the peak mean nothing here.
                row.update(fraction_of_peak=None, kernel_fraction_of_peak=None, matmul_gflops_in_kernels=None,
                           share_outside_matmul=None)
            rows.append(row)
            out.write_text(json.dumps({"peak_gflops": peak, "threads": torch.get_num_threads(),
                                       "torch": torch.__version__, "rows": rows}, indent=1))
            speedup = f"{row['speedup_vs_baseline']:.2f}" if row["speedup_vs_baseline"] else "-"
            print(f"{case:<15} {variant:<21} {row['ms_per_step']:>9.1f} {speedup:>7} {row['gflop_per_step']:>10.2f} "
                  f"{row['achieved_gflops']:>8.0f} {percent(row['fraction_of_peak'], 6)} "
                  f"{percent(row['kernel_fraction_of_peak'], 11)} {percent(row['share_outside_matmul'], 9)}",
                  flush=True)


if __name__ == "__main__":
    main()
