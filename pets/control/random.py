"""Uniform random actions: the first trials' controller, which collects data before any model."""

from __future__ import annotations

from typing import Any

import numpy as np


class RandomAgent:
    def __init__(self, lower: np.ndarray, upper: np.ndarray, generator: np.random.Generator):
        self.lower, self.upper, self.generator = lower, upper, generator

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.generator.uniform(self.lower, self.upper)

    def state_dict(self) -> dict[str, Any]:
        """Its random stream's state (numpy's bit-generator dict)."""
        return self.generator.bit_generator.state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.generator.bit_generator.state = state
