"""Replay buffer of transitions in numpy, saved and loaded as plain ``.npz`` (no pickle)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from pets.models.base import Transitions

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


class ReplayBuffer:
    def __init__(self, obs_dim: int, act_dim: int, capacity: int = 1_000_000):
        self.capacity = capacity
        self.data = {
            "obs": np.zeros((capacity, obs_dim), np.float32),
            "action": np.zeros((capacity, act_dim), np.float32),
            "reward": np.zeros(capacity, np.float32),
            "next_obs": np.zeros((capacity, obs_dim), np.float32),
            "terminated": np.zeros(capacity, bool),
        }
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, reward: float, next_obs, terminated: bool) -> None:
        if self.size >= self.capacity:
            raise OverflowError(f"replay buffer is full ({self.capacity} transitions)")
        i = self.size
        for key, value in zip(FIELDS, (obs, action, reward, next_obs, terminated)):
            self.data[key][i] = value
        self.size += 1

    def transitions(self) -> Transitions:
        return Transitions(*(self.data[key][: self.size] for key in ("obs", "action", "next_obs", "reward",
                                                                   "terminated")))

    def last_episode(self, steps: int) -> np.ndarray:
        """The states ``[steps + 1, obs_dim]`` of the last ``steps`` transitions (an episode's)."""
        start = self.size - steps
        return np.concatenate([self.data["obs"][start : self.size], self.data["next_obs"][self.size - 1 : self.size]])

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The stored transitions, one tensor per field (for checkpoints)."""
        return {key: torch.from_numpy(self.data[key][: self.size].copy()) for key in FIELDS}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        size = len(state["obs"])
        if size > self.capacity:
            raise ValueError(f"it holds {size} transitions, more than this config's {self.capacity}")
        for key in FIELDS:
            self.data[key][:size] = state[key].numpy()
        self.size = size

    def save(self, path: str | Path) -> None:
        """Atomic: write beside the target, then rename over it."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez(f, **{key: value[: self.size] for key, value in self.data.items()})
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | Path, capacity: int = 1_000_000) -> ReplayBuffer:
        with np.load(path, allow_pickle=False) as stored:
            obs, action = stored["obs"], stored["action"]
            buffer = cls(obs.shape[1], action.shape[1], max(capacity, len(obs)))
            for key in FIELDS:
                buffer.data[key][: len(obs)] = stored[key]
            buffer.size = len(obs)
        return buffer
