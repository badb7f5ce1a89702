"""hindex_rl: dexterous-hand tasks from pixels, demonstrations, and DAPG on any hindex_repr encoder.

>>> import hindex_rl
>>> hindex_rl.list_tasks()
['door', 'hammer', 'pen', 'relocate']
>>> run = hindex_rl.load_run("runs/door-state-0")   # doctest: +SKIP

Importing ``hindex_rl`` is cheap: it loads the task registry and configs only. torch, mujoco
and the OpenGL setup (EGL with a GPU, OSMesa on CPU, unless ``MUJOCO_GL`` is set) come when
a name that needs them is first used (``make``, ``train``, ``load_run``...).
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

from hindex_repr.import_guard import load_triton_first
from hindex_repr.version import __version__

if os.environ.get("MUJOCO_GL", "").strip().lower() == "osmesa":
    # triton's LLVM must load before OSMesa's (see hindex_repr.import_guard): then a notebook may
    # `import mujoco` right after `import hindex_rl`.
    load_triton_first()

from .config import TrainConfig
from .tasks import CameraSpec, TaskSpec, get_task, list_suites, list_tasks, register_task

# name -> module that defines it; imported on first access (PEP 562), so that importing the
# package does not import torch or mujoco.
_LAZY = {
    "AdroitEnv": "envs",
    "make": "envs",
    "make_vector": "envs",
    "CombinedFeatures": "features",
    "EncoderFeatures": "features",
    "FeaturesExtractor": "features",
    "ProprioFeatures": "features",
    "StateFeatures": "features",
    "make_features": "features",
    "Trainer": "trainer",
    "TrainingDiverged": "trainer",
    "train": "trainer",
    "EvalResult": "evaluate",
    "Rollout": "evaluate",
    "Run": "evaluate",
    "load_run": "evaluate",
}
_SUBMODULES = ("agent", "algos", "demos", "envs", "evaluate", "features", "metrics", "plots", "progress", "sampler",
               "simcheck", "state_rollouts", "trainer")  # fmt: skip

if TYPE_CHECKING:
    from . import algos, demos, envs
    from .envs import AdroitEnv, make, make_vector
    from .evaluate import EvalResult, Rollout, Run, load_run
    from .features import (
        CombinedFeatures,
        EncoderFeatures,
        FeaturesExtractor,
        ProprioFeatures,
        StateFeatures,
        make_features,
    )
    from .trainer import Trainer, TrainingDiverged, train


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'hindex_rl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))


__all__ = [
    "AdroitEnv",
    "CameraSpec",
    "CombinedFeatures",
    "EncoderFeatures",
    "EvalResult",
    "FeaturesExtractor",
    "ProprioFeatures",
    "Rollout",
    "Run",
    "StateFeatures",
    "TaskSpec",
    "TrainConfig",
    "Trainer",
    "TrainingDiverged",
    "__version__",
    "algos",
    "demos",
    "envs",
    "get_task",
    "list_suites",
    "list_tasks",
    "load_run",
    "make",
    "make_features",
    "make_vector",
    "register_task",
    "train",
]
