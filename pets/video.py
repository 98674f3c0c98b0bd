"""Off-screen rendering and video files: GIF for TensorBoard, MP4 (or GIF) for evaluation.

MuJoCo renders without a display through OSMesa (software, CPU) or EGL (GPU); which one is
read from ``MUJOCO_GL`` when ``mujoco`` is imported, so ``choose_offscreen_backend`` must run
before any MuJoCo env is created. Rendering is optional: where no back end works, runs train
without videos and say so in one line.
"""

from __future__ import annotations

import gc
import importlib.util
import io
import os
import subprocess
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
from PIL import Image

FRAME_SIZE = (160, 120)  # width, height in pixels


# A 16x16 render of a one-sphere scene: what a back end must manage before we choose it.
_PROBE = """
import mujoco
model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=".1"/></worldbody></mujoco>')
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
renderer = mujoco.Renderer(model, 16, 16)
renderer.update_scene(data)
assert renderer.render().shape == (16, 16, 3)
renderer.close()
"""
_chosen: tuple[str | None, str] | None = None


def _probe(backend: str) -> str | None:
    """None if MuJoCo renders with ``backend`` in a fresh process here, else why not (one line).
    A subprocess, because a back end that fails can make ``import mujoco`` itself fail."""
    env = os.environ | {"MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return "timed out"
    if done.returncode == 0:
        return None
    lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
    return lines[-1][:160] if lines else f"exit code {done.returncode}"


def _mujoco_imported() -> bool:
    return "mujoco" in sys.modules


def choose_offscreen_backend(gpu: bool = False) -> tuple[str | None, str]:
    """Choose MuJoCo's off-screen back end by what renders here, before MuJoCo is imported.

    Returns ``(backend, note)``: ``backend`` is what ``MUJOCO_GL`` now says (None: no renderer
    works, videos should be off) and ``note`` says why, in one line. A ``MUJOCO_GL`` the user set
    is kept if it renders and dropped (so that MuJoCo still imports) if it does not. On Linux
    without a display, EGL and OSMesa are probed (EGL first with a GPU, OSMesa first without);
    elsewhere MuJoCo's own default stands. The answer is cached for the process.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    user_choice = os.environ.get("MUJOCO_GL")
    if _mujoco_imported():  # too late to choose: whatever it imported with stands
        _chosen = (user_choice or "default", "MuJoCo was imported before the renderer was chosen")
    elif user_choice:
        reason = _probe(user_choice)
        if reason is None:
            if user_choice in ("egl", "osmesa"):
                os.environ.setdefault("PYOPENGL_PLATFORM", user_choice)
            _chosen = (user_choice, f"MUJOCO_GL={user_choice} (set by the user)")
        else:
            del os.environ["MUJOCO_GL"]
            _chosen = (None, f"MUJOCO_GL={user_choice} does not render here ({reason})")
    elif not sys.platform.startswith("linux") or os.environ.get("DISPLAY"):
        _chosen = ("default", "MuJoCo's default renderer (a display or a non-Linux system)")
    else:
        reasons = []
        for backend in ("egl", "osmesa") if gpu else ("osmesa", "egl"):
            reason = _probe(backend)
            if reason is None:
                os.environ["MUJOCO_GL"] = os.environ["PYOPENGL_PLATFORM"] = backend
                _chosen = (backend, f"off-screen rendering through {backend}")
                break
            reasons.append(f"{backend}: {reason}")
        else:
            _chosen = (None, "no off-screen renderer works here (" + "; ".join(reasons) + "); for videos on a "
                       "CPU install libosmesa6 (apt-get install libosmesa6), on a GPU the EGL driver")
    return _chosen


def make_render_env(make_env: Callable[..., gym.Env]) -> gym.Env:
    """``make_env`` with ``render_mode='rgb_array'``, at ``FRAME_SIZE`` where the env takes a
    size; the plain env (with a warning) where it cannot render at all."""
    width, height = FRAME_SIZE
    try:
        return make_env(render_mode="rgb_array", width=width, height=height)
    except TypeError:  # not a MuJoCo env: no width/height arguments
        pass
    try:
        return make_env(render_mode="rgb_array")
    except Exception as error:  # envs refuse render modes in their own ways
        warnings.warn(f"the env cannot render ({type(error).__name__}: {error}); videos are skipped",
                      stacklevel=2)
        return make_env()


def try_render(env: gym.Env) -> np.ndarray | None:
    """One ``[H, W, 3]`` uint8 frame at ``FRAME_SIZE``, or None (with a warning) where off-screen
    rendering does not work here."""
    try:
        frame = env.render()
    except Exception as error:  # GL back ends fail in many ways (missing library, no device)
        warnings.warn(f"off-screen rendering failed ({type(error).__name__}: {error}); videos are skipped. "
                      "On a CPU install libosmesa6; on a GPU, the EGL driver.",
                      stacklevel=2)
        return None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        warnings.warn(f"env.render() gave {type(frame).__name__}, not an RGB frame; videos are skipped",
                      stacklevel=2)
        return None
    if frame.shape[1::-1] != FRAME_SIZE:
        frame = np.asarray(Image.fromarray(frame[..., :3]).resize(FRAME_SIZE))
    return np.ascontiguousarray(frame[..., :3], dtype=np.uint8)


def close_env(env: gym.Env) -> None:
    """Close ``env`` and finalise its MuJoCo renderer now, while the GL library is loaded:
    mujoco's OSMesa context frees itself again when garbage-collected, and at interpreter exit
    that second free fails with a traceback (its module is already gone)."""
    renderer = getattr(env.unwrapped, "mujoco_renderer", None)
    env.close()
    viewers = getattr(renderer, "_viewers", None)
    if isinstance(viewers, dict):
        viewers.clear()
        renderer.viewer = None
        gc.collect()


def encode_gif(frames: list[np.ndarray], fps: float) -> bytes:
    """Frames ``[H, W, 3]`` uint8 -> an animated GIF that loops."""
    images = [Image.fromarray(frame) for frame in frames]
    out = io.BytesIO()
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=max(int(round(1000 / fps)), 20), loop=0)
    return out.getvalue()


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """``.gif`` through Pillow; anything else (``.mp4``) through imageio's ffmpeg writer, or a GIF
    beside it (with one line saying so) where the ``video`` extra is not installed. Returns the
    path written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() != ".gif" and (importlib.util.find_spec("imageio") is None
                                          or importlib.util.find_spec("imageio_ffmpeg") is None):
        print(f"{path.suffix} needs imageio-ffmpeg (pip install -e '.[video]'): writing a GIF instead",
              file=sys.stderr)
        path = path.with_suffix(".gif")
    if path.suffix.lower() == ".gif":
        path.write_bytes(encode_gif(frames, fps))
        return path
    import imageio.v2 as imageio  # imports ffmpeg bindings: only when asked for

    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=8) as writer:
        for frame in frames:
            writer.append_data(frame)
    return path
