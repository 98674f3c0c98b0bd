"""Checkpoints and resume: SIGKILL mid-trial loses nothing completed, and the resumed run is
the uninterrupted one; corrupt, missing and unwritable checkpoints are reported."""

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import train
from pets.build import build
from pets.checkpoint import CheckpointError, checkpoint_path, load_checkpoint, load_latest_checkpoint
from pets.config import load_config
from pets.tasks import get_task
from pets.trainer import Trainer

ROOT = Path(__file__).parents[1]
DEBUG = ROOT / "configs" / "debug.yaml"
# Long enough trials that a kill right after trial 1's checkpoint lands inside trial 2.
RUN = ["trials=3", "trial_length=60", "video_every=0", "progress=false", "tensorboard=false"]


def returns(run_dir: Path) -> list[float]:
    return [json.loads(line)["eval/return"] for line in (run_dir / "trials.jsonl").read_text().splitlines()]


def only_run(parent: Path) -> Path:
    (run_dir,) = parent.iterdir()
    return run_dir


def train_process(*args: str) -> list[str]:
    return [sys.executable, str(ROOT / "train.py"), *args]


def test_sigkill_mid_trial_then_resume_matches_an_uninterrupted_run(tmp_path):
    env = os.environ | {"OMP_NUM_THREADS": "1"}  # the same threads (and so the same sums) in every process
    subprocess.run(train_process("--config", str(DEBUG), f"run_dir={tmp_path / 'whole'}", *RUN), env=env,
                   check=True, capture_output=True)
    whole = only_run(tmp_path / "whole")

    process = subprocess.Popen(train_process("--config", str(DEBUG), f"run_dir={tmp_path / 'killed'}", *RUN),
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and process.poll() is None:
        done = list((tmp_path / "killed").glob(f"*/checkpoints/{checkpoint_path(Path(), 1).name}.sha256"))
        if done:
            break
        time.sleep(0.005)
    process.send_signal(signal.SIGKILL)
    process.wait()
    killed = only_run(tmp_path / "killed")
    assert not checkpoint_path(killed, 2).exists(), "the kill came after trial 2 finished: not mid-trial"

    # Nothing completed is lost: trials 0 and 1 are in the checkpoint, whole.
    state, path = load_latest_checkpoint(killed)
    assert path == checkpoint_path(killed, 1)
    assert len(state["buffer"]["obs"]) == 2 * 60
    assert [row["trial"] for row in state["history"]] == [0, 1]

    resumed = subprocess.run(train_process("--resume", str(killed)), env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    assert "from trial_0001.pt: next trial 2" in resumed.stdout
    assert returns(killed) == returns(whole)
    assert len(returns(killed)) == 4
    final_whole, final_killed = (load_latest_checkpoint(run)[0] for run in (whole, killed))
    for key in ("obs", "action", "reward"):
        torch.testing.assert_close(final_killed["buffer"][key], final_whole["buffer"][key], rtol=0, atol=0)


def make_trainer(run_dir: Path, *overrides: str) -> Trainer:
    cfg = load_config(DEBUG, [*RUN, "trials=2", "trial_length=20", *overrides])
    task = get_task(cfg.task)
    return Trainer(cfg, build(cfg, task), run_dir)


def test_a_corrupt_newest_checkpoint_falls_back_to_the_previous_one(tmp_path):
    make_trainer(tmp_path).run()
    newest = checkpoint_path(tmp_path, 2)
    data = bytearray(newest.read_bytes())
    data[len(data) // 2] ^= 0xFF
    newest.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(newest)
    with pytest.warns(UserWarning, match="corrupt.*falling back to trial_0001.pt"):
        state, path = load_latest_checkpoint(tmp_path)
    assert path == checkpoint_path(tmp_path, 1) and state["next_trial"] == 2
    # Only the newest two are kept.
    assert sorted(p.name for p in (tmp_path / "checkpoints").glob("*.pt")) == ["trial_0001.pt", "trial_0002.pt"]


def test_truncated_checkpoints_everywhere_give_one_clear_error(tmp_path, capsys):
    assert train.main(["--config", str(DEBUG), f"run_dir={tmp_path}", *RUN, "trials=1", "trial_length=20"]) == 0
    run_dir = only_run(tmp_path)
    for path in (run_dir / "checkpoints").glob("*.pt"):
        path.write_bytes(path.read_bytes()[:100])
    capsys.readouterr()
    assert train.main(["--resume", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "no usable checkpoint" in err and "truncated" in err and "Traceback" not in err


def test_checkpoints_load_without_pickle(tmp_path):
    class Payload:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    path = checkpoint_path(tmp_path, 0)
    path.parent.mkdir(parents=True)
    torch.save({"format": 1, "evil": Payload()}, path)
    import hashlib

    path.with_name(path.name + ".sha256").write_text(hashlib.sha256(path.read_bytes()).hexdigest())
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_checkpoint(path)


def test_resume_of_a_missing_run_directory_is_one_error(tmp_path, capsys):
    assert train.main(["--resume", str(tmp_path / "nope")]) == 2
    assert "not a run directory" in capsys.readouterr().err


def test_disk_full_while_checkpointing_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    trainer = make_trainer(tmp_path, "trials=2")
    real_replace = os.replace

    def replace(src, dst):
        # Trial 0's files go through; then the disk is full.
        if str(dst).endswith(checkpoint_path(tmp_path, 1).name):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(CheckpointError, match="No space left on device.*last good checkpoint is trial_0000.pt"):
        trainer.run()
    state, path = load_latest_checkpoint(tmp_path)
    assert path == checkpoint_path(tmp_path, 0) and len(state["buffer"]["obs"]) == 20
    assert not list((tmp_path / "checkpoints").glob("*.tmp"))


def test_nan_in_training_stops_with_a_message_and_keeps_the_checkpoint(tmp_path, monkeypatch, capsys):
    from pets.models.ensemble import EnsembleModel

    original = EnsembleModel.fit

    def poisoned_fit(self, data, generator, **kwargs):
        data.next_obs[3, 0] = np.nan  # a corrupted observation reaches the model
        return original(self, data, generator, **kwargs)

    monkeypatch.setattr(EnsembleModel, "fit", poisoned_fit)
    code = train.main(["--config", str(DEBUG), f"run_dir={tmp_path}", *RUN])
    assert code == 1
    err = capsys.readouterr().err
    assert "non-finite" in err and "--resume" in err and "Traceback" not in err
    run_dir = only_run(tmp_path)
    state, path = load_latest_checkpoint(run_dir)
    assert path == checkpoint_path(run_dir, 0) and len(state["buffer"]["obs"]) == 60
