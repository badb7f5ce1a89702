"""hindex_repr: the H-InDex encoder zoo, BatchNorm adapters and stage-2 adaptation.

>>> from hindex_repr import load_encoder
>>> enc = load_encoder("rrl", weights=None)   # random weights: enc.pretrained is False
>>> enc.encode(frames_uint8_nhwc).shape        # doctest: +SKIP
torch.Size([N, 2048])

Public modules: ``io`` (atomic writes, JSON, digests; torch-free), ``tensors`` (safetensors and
torch checkpoints), ``downloads``, ``videos`` (the demo-video format), ``figures``, ``rundir``
(the run-folder contract), ``cli_app`` (the CLI conventions both commands share), ``adapters``,
``stage2``, ``errors``, ``version``.

Importing the package, ``errors``, ``io``, ``version`` or ``cli_app`` is cheap: torch and the
encoder families load when a name that needs them is first used (``load_encoder``,
``list_encoders``, ``Encoder``...), as ``hindex_rl`` already does (PEP 562).
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

from .errors import (
    AdapterMismatchError,
    CheckpointLayoutError,
    ChecksumError,
    ConfigError,
    DataError,
    HindexError,
    RunDirError,
    UnknownEncoderError,
    UnsafeCheckpointError,
    WeightsNotFoundError,
)
from .import_guard import check_import_order, load_triton_first
from .io import hindex_home, is_offline
from .version import DISTRIBUTION, __version__

check_import_order()  # refuse the order that would crash once torchvision loads (see import_guard)
if os.environ.get("MUJOCO_GL", "").strip().lower() == "osmesa":
    load_triton_first()  # then mujoco may be imported before the encoders load

_LAZY = {
    "EncoderCfg": "cfg",
    "PreprocessCfg": "cfg",
    "Source": "cfg",
    "Encoder": "encoder",
    "ResNetEncoder": "encoder",
    "load_encoder": "load",
    "has_task_weights": "load",
    "get_entry": "load",
    "list_encoders": "load",
}
"""Name -> module defining it, imported on first access."""

if TYPE_CHECKING:
    from . import encoders
    from .cfg import EncoderCfg, PreprocessCfg, Source
    from .encoder import Encoder, ResNetEncoder
    from .load import get_entry, has_task_weights, list_encoders, load_encoder


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    if name == "encoders":
        return importlib.import_module(f"{__name__}.encoders")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | {"encoders"})


__all__ = [
    "DISTRIBUTION",
    "AdapterMismatchError",
    "CheckpointLayoutError",
    "ChecksumError",
    "ConfigError",
    "DataError",
    "Encoder",
    "EncoderCfg",
    "HindexError",
    "PreprocessCfg",
    "ResNetEncoder",
    "RunDirError",
    "Source",
    "UnknownEncoderError",
    "UnsafeCheckpointError",
    "WeightsNotFoundError",
    "__version__",
    "encoders",
    "get_entry",
    "has_task_weights",
    "hindex_home",
    "is_offline",
    "list_encoders",
    "load_encoder",
]
