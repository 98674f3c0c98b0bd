"""Peak memory of a run, estimated from its config before the first trial.

A planner with a population of a billion does not fail politely: the kernel's out-of-memory
killer ends the process without a word. ``check_memory`` estimates the largest tensors a run
holds at once (planning, model fitting, the replay buffer) and refuses, with one line, a
config that cannot fit in the memory available now. The estimate counts the tensors that
scale with the config; ``tests/test_memory.py`` checks it against the measured peak.
"""

from __future__ import annotations

import os

import torch

from pets.config import Config, ConfigError

FLOAT_BYTES = 4
GIB = 2**30


def planning_bytes(cfg: Config, obs_dim: int, act_dim: int, out_dim: int) -> int:
    """The tensors one call of the planner's objective holds at its peak.

    Per particle row (``population x particles`` of them): the states, model outputs, noise and
    actions of the whole horizon (kept for the batched reward), the reward function's
    temporaries over them, and the hidden activations of one model step. Modes that send every
    row through every member (expectation, ds, mm) multiply the activations by the members.
    """
    p, m = cfg.planner, cfg.model
    rows = p.population * (1 if p.propagation == "expectation" else p.particles)
    members_per_row = m.members if p.propagation in ("expectation", "ds", "mm") else 1
    trajectory = (p.horizon + 1) * (4 * obs_dim + 2 * out_dim + 2 * act_dim + 4)
    activations = 3 * members_per_row * (m.hidden_size + out_dim)
    candidates = 6 * p.horizon * act_dim * p.population  # samples, clipped copies, elites
    return FLOAT_BYTES * (rows * (trajectory + activations) + candidates)


def fitting_bytes(cfg: Config, transitions: int, in_dim: int, out_dim: int) -> int:
    """Model fitting on ``transitions``: inputs and targets per member (bootstrap copies) and one
    evaluation pass over all of them (three hidden activations alive at a time)."""
    m = cfg.model
    return FLOAT_BYTES * m.members * transitions * (2 * (in_dim + out_dim) + 3 * m.hidden_size)


def buffer_bytes(transitions: int, obs_dim: int, act_dim: int) -> int:
    return FLOAT_BYTES * transitions * (2 * obs_dim + act_dim + 2)


def available_bytes(device: torch.device) -> int:
    """Memory free for this process now: the GPU's free memory, or the host's MemAvailable."""
    if device.type == "cuda":
        free, _ = torch.cuda.mem_get_info(device)
        return int(free)
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")


def check_memory(cfg: Config, obs_dim: int, act_dim: int, in_dim: int, out_dim: int, transitions: int,
                 device: torch.device) -> dict[str, int]:
    """The estimate per part, in bytes; a ``ConfigError`` naming the largest part if the total
    exceeds the memory available on ``device`` (the buffer always lives on the host)."""
    parts = {"planning": planning_bytes(cfg, obs_dim, act_dim, out_dim),
             "model fitting": fitting_bytes(cfg, transitions, in_dim, out_dim)}
    host = buffer_bytes(transitions, obs_dim, act_dim)
    on_device = sum(parts.values()) + (host if device.type != "cuda" else 0)
    free = available_bytes(device)
    largest = max(parts, key=parts.get)
    hint = {"planning": "lower planner.population, planner.particles or planner.horizon",
            "model fitting": "lower trials, trial_length, model.ensemble_size or model.hidden_size"}[largest]
    if on_device > free:
        raise ConfigError(f"this config needs about {on_device / GIB:.1f} GiB ({largest}: "
                          f"{parts[largest] / GIB:.1f} GiB) but {free / GIB:.1f} GiB is available on "
                          f"{device.type}; {hint}")
    host_free = available_bytes(torch.device("cpu"))
    if device.type == "cuda" and host > host_free:
        raise ConfigError(f"the replay buffer needs about {host / GIB:.1f} GiB of host memory but "
                          f"{host_free / GIB:.1f} GiB is available; lower trials or trial_length")
    return parts | {"replay buffer": host}
