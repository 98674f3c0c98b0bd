"""Runs sharing a machine split its cores between them (pets/threads.py)."""

import os
import subprocess
import sys

import torch

from pets.threads import ThreadBudget, live_runs


def test_threads_follow_the_runs_alive(tmp_path, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = torch.get_num_threads()
    try:
        budget = ThreadBudget(None, registry=tmp_path, interval_s=0.0)
        budget.cores = 4
        budget.refresh()
        assert torch.get_num_threads() == 4 and live_runs(tmp_path) == 1  # alone: every core
        other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
        (tmp_path / str(other.pid)).touch()
        budget.refresh()
        assert torch.get_num_threads() == 2  # two runs: half each
        other.kill()
        other.wait()
        budget.refresh()
        assert torch.get_num_threads() == 4 and not (tmp_path / str(other.pid)).exists()  # dead entry removed
        budget.close()
        assert live_runs(tmp_path) == 0
    finally:
        torch.set_num_threads(before)


def test_a_fixed_count_is_kept(tmp_path, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = torch.get_num_threads()
    try:
        (tmp_path / str(os.getppid())).touch()  # another run alive
        budget = ThreadBudget(1, registry=tmp_path, interval_s=0.0)
        budget.refresh()
        assert torch.get_num_threads() == 1 and not budget.shared
        assert (tmp_path / str(os.getpid())).exists()  # a fixed run registers, so that shared runs count it
        budget.close()
    finally:
        torch.set_num_threads(before)
