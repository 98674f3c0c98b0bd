"""What a newcomer types wrong: each gets one line naming the key or the cause, exit code 2,
and no run directory."""

import importlib.util
import os
import sys
from pathlib import Path

import pytest
import torch

import train
from pets import video

DEBUG = str(Path(__file__).parents[1] / "configs" / "debug.yaml")
QUIET = ["video_every=0", "progress=false", "tensorboard=false"]


def refused(tmp_path, capsys, *argv: str) -> str:
    """Run train.py with ``argv``; assert exit 2, one error line, no traceback, no run directory."""
    capsys.readouterr()
    code = train.main(["--config", DEBUG, f"run_dir={tmp_path / 'runs'}", *QUIET, *argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "runs").exists()
    return lines[0]


def test_negative_seed(tmp_path, capsys):
    assert "'seed'" in refused(tmp_path, capsys, "seed=-5")


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_cuda(tmp_path, capsys):
    line = refused(tmp_path, capsys, "device=cuda")
    assert "'device'" in line and "device=cpu" in line


def test_population_that_cannot_fit(tmp_path, capsys):
    line = refused(tmp_path, capsys, "planner.population=1000000000")
    assert "GiB" in line and "available" in line and "planner.population" in line


@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
def test_non_finite_numbers(tmp_path, capsys, value):
    assert "'model.lr'" in refused(tmp_path, capsys, f"model.lr={value}")


@pytest.mark.skipif(importlib.util.find_spec("Box2D") is not None, reason="Box2D is installed here")
def test_env_with_a_missing_dependency(tmp_path, capsys):
    line = refused(tmp_path, capsys, "task=BipedalWalker-v3")
    assert "BipedalWalker-v3" in line and "pip install" in line


def test_options_after_overrides(tmp_path, capsys):
    code = train.main([f"run_dir={tmp_path}", "seed=3", "--config", DEBUG, "trials=0", *QUIET])
    assert code == 0
    (run_dir,) = tmp_path.iterdir()
    assert run_dir.name.startswith("cartpole_swingup__debug__seed3__")


def test_resume_before_the_first_checkpoint(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text(Path(DEBUG).read_text())  # killed right after it was written
    assert train.main(["--resume", str(run_dir)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nothing was saved yet" in err
    assert f"python train.py --config {run_dir / 'config.yaml'}" in err
    assert sorted(p.name for p in run_dir.iterdir()) == ["config.yaml"]  # untouched


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the off-screen probe is for Linux")
def test_no_renderer_means_no_videos_and_one_line(tmp_path, capsys, monkeypatch):
    """Where neither OSMesa nor EGL renders, the run trains without videos and says so once."""
    monkeypatch.setattr(video, "_chosen", None)
    monkeypatch.setattr(video, "_mujoco_imported", lambda: False)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setattr(video, "_probe", lambda backend: f"{backend} library not found")
    code = train.main(["--config", DEBUG, f"run_dir={tmp_path}", "video_every=1", "progress=false", "trials=1"])
    err = capsys.readouterr().err
    assert code == 0, err
    (line,) = [line for line in err.splitlines() if "videos off" in line]
    assert "osmesa library not found" in line and "egl library not found" in line and "libosmesa6" in line
    assert "MUJOCO_GL" not in os.environ
    (run_dir,) = tmp_path.iterdir()
    assert len((run_dir / "trials.jsonl").read_text().splitlines()) == 2  # trained to the end


def test_a_users_mujoco_gl_that_does_not_render_is_dropped(monkeypatch):
    """MUJOCO_GL=osmesa without OSMesa would make ``import mujoco`` itself fail."""
    monkeypatch.setattr(video, "_chosen", None)
    monkeypatch.setattr(video, "_mujoco_imported", lambda: False)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(video, "_probe", lambda backend: "AttributeError: no OSMesa")
    backend, note = video.choose_offscreen_backend()
    assert backend is None and "MUJOCO_GL=osmesa does not render here" in note
    assert "MUJOCO_GL" not in os.environ


def test_the_probe_reports_a_back_end_that_cannot_load():
    """A real probe, in a subprocess: an unknown back end fails there, not here."""
    reason = video._probe("no-such-backend")
    assert reason is not None and "no-such-backend" in reason.lower()
