"""One training run from the command line: what ``train.py`` and each sweep task run.

``main(["--config", path, "key=value", ...])`` or ``main(["--resume", run_dir, ...])``; the
return value is the process exit code (0 done, 1 stopped during training, 2 bad input).
Overrides on resume apply on top of the run's own config (e.g. ``trials=30`` extends it).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import pets  # noqa: F401  (registers pets/ envs)
from pets.build import build
from pets.checkpoint import CHECKPOINT_DIR, CheckpointError, load_latest_checkpoint
from pets.config import ConfigError, flatten, load_config, to_yaml
from pets.control.mpc import native_bfloat16
from pets.logger import Logger
from pets.tasks import UnsupportedTaskError, get_task
from pets.trainer import Trainer

DEFAULT_CONFIG = Path(__file__).parents[1] / "configs" / "cartpole.yaml"
COMPARED_METRICS = ("eval/return", "eval/test_return_mean", "eval/test_success_rate")


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"warning: {message}\n"


def main(argv: list[str] | None = None, on_start: Callable[[Path], None] | None = None) -> int:
    """``on_start(run_dir)`` is called once the run directory exists (sweeps record it)."""
    parser = argparse.ArgumentParser(prog="train.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), help="YAML config file")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue this run from its last good checkpoint")
    parser.add_argument("overrides", nargs="*", help="key=value overrides, e.g. planner.horizon=20")
    args = parser.parse_intermixed_args(argv)  # options and overrides in any order
    warnings.formatwarning = _one_line_warning
    # Build everything (and check the config, task and checkpoint) before touching the disk.
    try:
        if args.resume:
            run_dir = Path(args.resume)
            if not run_dir.is_dir():
                raise ConfigError(f"--resume {run_dir}: not a run directory (no such directory)")
            if not (run_dir / "config.yaml").is_file():
                raise ConfigError(f"--resume {run_dir}: not a run directory (no config.yaml): nothing of a run "
                                  "was saved there; start it again with python train.py --config CONFIG [key=value]")
            if not any((run_dir / CHECKPOINT_DIR).glob("trial_*")):
                again = f"python train.py --config {run_dir / 'config.yaml'}"
                raise ConfigError(f"--resume {run_dir}: nothing was saved yet (the run stopped before its first "
                                  f"checkpoint); start it again with: {again}")
            cfg = load_config(run_dir / "config.yaml", args.overrides)
        else:
            cfg = load_config(args.config, args.overrides)
        task = get_task(cfg.task)
        if not args.resume:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = Path(cfg.run_dir) / f"{task.name}__{cfg.name}__seed{cfg.seed}__{stamp}"
        trainer = Trainer(cfg, build(cfg, task), run_dir)
        if args.resume:
            try:
                state, path = load_latest_checkpoint(run_dir)
                trainer.restore(state)
            except BaseException:
                trainer.close()
                raise
            print(f"resuming {run_dir} from {path.name}: next trial {trainer.next_trial}", flush=True)
    except (ConfigError, UnsupportedTaskError, CheckpointError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2

    run_dir.mkdir(parents=True, exist_ok=bool(args.resume))
    (run_dir / "config.yaml").write_text(to_yaml(cfg))
    logger = Logger(run_dir, tensorboard=cfg.tensorboard, history=trainer.history)
    logger.text("config", "```yaml\n" + to_yaml(cfg) + "```")
    logger.hparams(flatten(cfg), COMPARED_METRICS)
    dtype = getattr(trainer.parts.agent, "dtype", None)  # planner.precision as resolved on this machine
    if dtype is not None:
        name = str(dtype).removeprefix("torch.")
        logger.text("planner/dtype", name)
        if cfg.planner.precision == "auto":
            native = {True: "yes", False: "no", None: "unknown"}[native_bfloat16(trainer.parts.device)]
            print(f"planner.precision=auto: planning in {name} (native bf16 matmuls on this "
                  f"{trainer.parts.device.type}: {native})", flush=True)
    print(f"run directory: {run_dir}", flush=True)
    if on_start:
        on_start(run_dir)
    resume_hint = f"resume with: python train.py --resume {run_dir}"
    try:
        trainer.run(logger)
    except FloatingPointError as error:
        print(f"error: {error}\nthe data collected so far is in {run_dir / 'buffer.npz'} and the last good "
              f"checkpoint in {run_dir / CHECKPOINT_DIR}; {resume_hint}", file=sys.stderr)
        return 1
    except CheckpointError as error:
        print(f"error: {error}\n{resume_hint} once fixed", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\ninterrupted: the trial in progress is lost, the ones before are kept; {resume_hint}",
              file=sys.stderr)
        return 130
    finally:
        trainer.close()
        logger.close()
    return 0
