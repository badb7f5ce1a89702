"""Demonstrations: the hand_dapg human demos and expert-policy rollouts, as plain arrays.

Sources, in order: an explicit file; ``data_dir`` / ``$HINDEX_DATA_DIR`` /
``$HINDEX_HOME/data`` (pickle-free ``.npz`` or an original ``*_demos.pickle``, read with a
restricted unpickler); for the human demos, a download from the hand_dapg repository.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from hindex_repr.serialization import file_digest

from ..envs.tasks import get_task
from .restricted_pickle import load_demo_pickle

HAND_DAPG_URL = (
    "https://raw.githubusercontent.com/aravindr93/hand_dapg/master/dapg/demonstrations/{task}-v0_demos.pickle"
)
INIT_KEYS = {
    "door": ("door_body_pos", "qpos", "qvel"),
    "hammer": ("board_pos", "qpos", "qvel"),
    "pen": ("desired_orien", "qpos", "qvel"),
    "relocate": ("obj_pos", "target_pos", "qpos", "qvel"),
}
Source = Literal["human", "expert"]


@dataclass
class Demo:
    """One demonstration: stored observations (before each action), actions, rewards."""

    init_state: dict[str, np.ndarray]
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)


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
    from hindex_repr import hindex_home

    dirs = [Path(data_dir)] if data_dir else []
    if os.environ.get("HINDEX_DATA_DIR"):
        dirs.append(Path(os.environ["HINDEX_DATA_DIR"]))
    dirs.append(hindex_home() / "data")
    return dirs


def find_file(names: list[str], data_dir: str | os.PathLike[str] | None = None) -> Path | None:
    for d in data_dirs(data_dir):
        for sub in ("adroit-demos", ""):
            for name in names:
                p = d / sub / name if sub else d / name
                if p.is_file():
                    return p
    return None


def load(
    task: str,
    source: Source | str | os.PathLike[str] = "expert",
    *,
    data_dir: str | os.PathLike[str] | None = None,
    download: bool = True,
) -> DemoSet:
    """Demonstrations for ``task``: ``source`` is ``"human"``, ``"expert"`` or a file path."""
    get_task(task)
    if source in ("human", "expert"):
        names = [f"{task}_demos.npz", f"{task}-v0_demos.pickle"] if source == "human" else [f"{task}_expert_demos.npz"]
        path = find_file(names, data_dir)
        if path is None and source == "human" and download:
            path = _download_human(task)
        if path is None:
            where = ", ".join(str(d) for d in data_dirs(data_dir))
            how = (
                f"run `hindex-rl demos generate --task {task} --episodes 25 --out "
                f"$HINDEX_HOME/data/{task}_expert_demos.npz`"
            )
            raise FileNotFoundError(
                f"no {source} demos for {task!r}: looked for {names} in {where}. "
                + (how if source == "expert" else f"Download {HAND_DAPG_URL.format(task=task)}.")
            )
    else:
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"demo file {path} does not exist")
        source = "file"
    demos, extra = _read(path, task)
    return DemoSet(task=task, source=str(source), demos=demos, path=path, sha256=file_digest(path), extra=extra)


def _read(path: Path, task: str) -> tuple[list[Demo], dict[str, np.ndarray]]:
    if path.suffix == ".npz":
        return _read_npz(path, task)
    if path.suffix in (".pickle", ".pkl"):
        return _read_pickle(path, task), {}
    raise ValueError(f"demo file {path}: expected a .npz or hand_dapg .pickle file")


def _read_npz(path: Path, task: str) -> tuple[list[Demo], dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        if "num_demos" not in z.files:
            raise ValueError(f"{path} is not a hindex/hand_dapg demo archive (no 'num_demos')")
        keys = [str(k) for k in z["init_keys"]] if "init_keys" in z.files else list(INIT_KEYS[task])
        demos = [
            Demo(
                init_state={k: z[f"{k}_{i}"] for k in keys},
                observations=z[f"obs_{i}"],
                actions=z[f"act_{i}"],
                rewards=z[f"rew_{i}"],
            )
            for i in range(int(z["num_demos"]))
        ]
        extra = {k: z[k] for k in z.files if not k[-1].isdigit() or "_" not in k}
    return demos, extra


def _read_pickle(path: Path, task: str) -> list[Demo]:
    raw = load_demo_pickle(path)
    if not isinstance(raw, list) or not raw or not isinstance(raw[0], dict):
        raise ValueError(f"{path}: expected a list of demo dicts, got {type(raw).__name__}")
    out = []
    for d in raw:
        isd = d["init_state_dict"]
        out.append(
            Demo(
                init_state={k: np.asarray(isd[k]) for k in INIT_KEYS[task] if k in isd},
                observations=np.asarray(d["observations"]),
                actions=np.asarray(d["actions"]),
                rewards=np.asarray(d["rewards"]),
            )
        )
    return out


def _download_human(task: str) -> Path | None:
    from hindex_repr import hindex_home
    from hindex_repr.weights import download_url, is_offline

    if is_offline():
        return None
    dst = hindex_home() / "data" / "adroit-demos" / f"{task}-v0_demos.pickle"
    try:
        download_url(HAND_DAPG_URL.format(task=task), dst)
    except OSError:
        return None
    return dst
