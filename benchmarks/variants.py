"""``--variant`` as the planner benchmarks take it: ``default`` (the config as it is) or
space-separated ``KEY=VALUE`` overrides of the keys a benchmark may vary."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path

from pets.config import ConfigError, load_config


def variant_overrides(parser: argparse.ArgumentParser, variant: str, sections: tuple[str, ...] = ("planner",),
                      configs: Iterable[Path] = ()) -> list[str]:
    """The overrides ``variant`` names, checked before any work: ``parser.error`` (one line, exit
    2) if one is outside ``sections`` (e.g. ``("planner", "model")``) or if it does not load on
    top of each of ``configs`` (a wrong key, type or value: ``planner.reward=sharp`` where the
    task has no such reward)."""
    overrides = [] if variant == "default" else variant.split()
    if any(not item.startswith(tuple(f"{section}." for section in sections)) for item in overrides):
        parser.error(f"--variant {variant!r}: only " + " and ".join(f"{section}.*" for section in sections)
                     + " keys may vary")
    for config in configs:
        try:
            load_config(config, overrides)
        except ConfigError as error:
            parser.error(f"--variant {variant!r} on {config}: {error}")
    return overrides
