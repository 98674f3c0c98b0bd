"""``--variant`` as the planner benchmarks take it: ``default`` (the config as it is) or
space-separated ``KEY=VALUE`` overrides of the keys a benchmark may vary."""

from __future__ import annotations

import argparse


def variant_overrides(parser: argparse.ArgumentParser, variant: str, sections: tuple[str, ...] = ("planner",)
                      ) -> list[str]:
    """The overrides ``variant`` names; ``parser.error`` (one line, exit 2) if one is outside
    ``sections`` (e.g. ``("planner", "model")``)."""
    overrides = [] if variant == "default" else variant.split()
    if any(not item.startswith(tuple(f"{section}." for section in sections)) for item in overrides):
        parser.error(f"--variant {variant!r}: only " + " and ".join(f"{section}.*" for section in sections)
                     + " keys may vary")
    return overrides
