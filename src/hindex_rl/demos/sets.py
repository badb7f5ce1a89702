"""Demonstration data: one demo, a set of them, and where demo files are looked for.

The data types both the readers (``dataset``) and the generators (``experts``) build on, in a
module of their own so neither imports the other for them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hindex_repr.errors import WeightsNotFoundError
from hindex_repr.io import hindex_home


class DemosNotFoundError(WeightsNotFoundError):
    """No demonstration file for a task and source (names where it looked and how to get one)."""


@dataclass
class Demo:
    """One demonstration: stored observations (before each action), actions, rewards."""

    init_state: dict[str, np.ndarray]
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    def head(self, steps: int | None) -> Demo:
        """The demo's first ``steps`` steps (observations, actions and rewards; same initial
        state); the whole demo when ``steps`` is None or not shorter."""
        if steps is None or steps >= len(self):
            return self
        return Demo(self.init_state, self.observations[:steps], self.actions[:steps], self.rewards[:steps])


@dataclass
class DemoSet:
    """Demonstrations of one task from one source, with the file they came from."""

    task: str
    source: str
    demos: list[Demo]
    path: Path | None = None
    sha256: str | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.demos)

    def __iter__(self):
        return iter(self.demos)

    def __getitem__(self, i: int) -> Demo:
        return self.demos[i]

    @property
    def num_steps(self) -> int:
        return sum(len(d) for d in self.demos)


def data_dirs(data_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """Folders searched for demo files."""
    dirs = [Path(data_dir)] if data_dir else []
    if os.environ.get("HINDEX_DATA_DIR"):
        dirs.append(Path(os.environ["HINDEX_DATA_DIR"]))
    dirs.append(hindex_home() / "data")
    return dirs


def find_file(names: list[str], data_dir: str | os.PathLike[str] | None = None) -> Path | None:
    for d in data_dirs(data_dir):
        for sub in ("adroit-demos", "dexmv-demos", ""):
            for name in names:
                p = d / sub / name if sub else d / name
                if p.is_file():
                    return p
    return None
