"""CPU threads for runs that share a machine.

Torch's OpenMP threads busy-wait for work between operations. Two runs with a thread per core
each on the same cores spin against each other: on a 2-core machine each slowed 17x
(docs/results.md, ``benchmarks/side_by_side.py``). Sleeping waits instead (``OMP_WAIT_POLICY=
PASSIVE``) cost a run alone 3x here. So a run that was given no thread count shares: every run
registers itself in a per-user folder, and every half second (on the main thread, between
steps and epochs) it sets its threads to ``cores // runs alive``. One run alone keeps every
core; two on two cores take one thread each and lose nothing to spinning.

``threads=N`` or ``OMP_NUM_THREADS`` in the environment fix the count instead. Fix it for runs
that must agree bit for bit (a rerun, a resumed run against an uninterrupted one): torch's float
sums depend on the thread count in their last bits, and over a run those bits grow into
different trajectories.
"""

from __future__ import annotations

import atexit
import os
import tempfile
import time
from pathlib import Path

import torch

TORCH_DEFAULT_THREADS = torch.get_num_threads()  # one per physical core, as torch chose at import
REGISTRY = Path(tempfile.gettempdir()) / f"pets-runs-{os.getuid() if hasattr(os, 'getuid') else 'user'}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask, which containers and taskset narrow)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def live_runs(registry: Path = REGISTRY) -> int:
    """Runs registered and still alive; entries of dead processes (a SIGKILL) are removed."""
    count = 0
    for entry in registry.glob("*"):
        try:
            pid = int(entry.name)
        except ValueError:
            continue
        if _alive(pid):
            count += 1
        else:
            entry.unlink(missing_ok=True)
    return count


class ThreadBudget:
    """Keeps ``torch.get_num_threads()`` at this run's share of the cores; ``refresh()`` is cheap
    to call every step (it looks at the registry at most every ``interval_s`` seconds)."""

    def __init__(self, threads: int | None, registry: Path = REGISTRY, interval_s: float = 0.5):
        self.registry, self.interval_s = registry, interval_s
        self.cores = min(usable_cores(), TORCH_DEFAULT_THREADS)
        self.shared = threads is None and "OMP_NUM_THREADS" not in os.environ
        self.next_check = 0.0
        self.entry: Path | None = None
        if threads is not None:
            torch.set_num_threads(threads)
        # Every run registers, a fixed one too, so that the shared ones count it; only the
        # shared ones follow the count.
        try:
            registry.mkdir(parents=True, exist_ok=True)
            self.entry = registry / str(os.getpid())
            self.entry.touch()
            atexit.register(self.close)
        except OSError:  # an unwritable temp folder: fall back to torch's default
            self.shared, self.entry = False, None
        self.refresh()

    def refresh(self) -> None:
        if not self.shared or time.monotonic() < self.next_check:
            return
        self.next_check = time.monotonic() + self.interval_s
        threads = max(1, self.cores // max(live_runs(self.registry), 1))
        if threads != torch.get_num_threads():
            torch.set_num_threads(threads)

    def close(self) -> None:
        if self.entry is not None:
            self.entry.unlink(missing_ok=True)
            self.entry = None
