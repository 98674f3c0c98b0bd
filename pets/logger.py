"""A thin logger: flat metric dicts to TensorBoard, a JSON-lines file and the console."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
from tensorboard.compat.proto.summary_pb2 import Summary
from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams
from tqdm import tqdm

from pets.video import encode_gif

CONSOLE_KEYS = ("eval/return", "eval/success", "eval/test_success_rate", "eval/violation", "eval/test_violation_rate",
                "eval/steps", "model/holdout_mse", "time/plan_ms_per_step", "time/trial_s")


class Logger:
    """``history``: the trials already done (a resumed run); ``trials.jsonl`` is rewritten to
    hold exactly those before new rows are appended, so a trial redone after a crash is not
    listed twice."""

    def __init__(self, run_dir: Path, tensorboard: bool = True, console: bool = True,
                 history: list[dict[str, float]] = ()):
        self.run_dir = Path(run_dir)
        self.writer = SummaryWriter(str(run_dir)) if tensorboard else None
        self.console = console
        path = self.run_dir / "trials.jsonl"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(json.dumps(row) + "\n" for row in history))
        os.replace(tmp, path)
        self.trials_file = open(path, "a")

    def text(self, tag: str, text: str) -> None:
        if self.writer:
            self.writer.add_text(tag, text)

    def hparams(self, values: dict[str, float | int | str | bool], metrics: tuple[str, ...]) -> None:
        """The config for TensorBoard's HParams tab, compared on the scalars named in ``metrics``."""
        if self.writer:
            for summary in hparams(values, dict.fromkeys(metrics, 0.0)):
                self.writer.file_writer.add_summary(summary)

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        if self.writer:
            for key, value in metrics.items():
                self.writer.add_scalar(key, value, step)

    def video(self, tag: str, frames: list[np.ndarray], fps: float, step: int) -> None:
        """Frames ``[H, W, 3]`` uint8 as an animated GIF (TensorBoard's Images tab plays it)."""
        if self.writer:
            height, width = frames[0].shape[:2]
            image = Summary.Image(height=height, width=width, colorspace=3,
                                  encoded_image_string=encode_gif(frames, fps))
            self.writer.file_writer.add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
            self.writer.flush()

    def figure(self, tag: str, figure, step: int) -> None:
        """A matplotlib figure (closed afterwards) in TensorBoard's Images tab."""
        if self.writer:
            self.writer.add_figure(tag, figure, step, close=True)
        else:
            import matplotlib.pyplot as plt

            plt.close(figure)

    def trial(self, metrics: dict[str, float]) -> None:
        """One row per trial: TensorBoard at step ``metrics['trial']``, the file, the console."""
        self.scalars({k: v for k, v in metrics.items() if k != "trial"}, int(metrics["trial"]))
        if self.writer:
            self.writer.flush()
        self.trials_file.write(json.dumps(metrics) + "\n")
        self.trials_file.flush()
        if self.console:
            parts = [f"{k.split('/')[-1]}={_fmt(metrics[k])}" for k in CONSOLE_KEYS if k in metrics]
            tqdm.write(f"trial {int(metrics['trial']):3d}  " + "  ".join(parts))  # above any progress bar

    def close(self) -> None:
        if self.writer:
            self.writer.close()
        self.trials_file.close()


def _fmt(value: float) -> str:
    return f"{value:.4g}" if isinstance(value, float) and math.isfinite(value) else str(value)
