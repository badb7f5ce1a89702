"""hindex_repr: the H-InDex encoder zoo, BatchNorm adapters and stage-2 adaptation.

>>> from hindex_repr import load_encoder
>>> enc = load_encoder("rrl", weights=None)   # random weights: enc.pretrained is False
>>> enc.encode(frames_uint8_nhwc).shape        # doctest: +SKIP
torch.Size([N, 2048])

Public modules: ``io`` (atomic writes, safetensors + JSON, digests, downloads, the demo-video
format), ``rundir`` (the run-folder contract), ``adapters``, ``stage2``, ``errors``.
"""

from importlib.metadata import PackageNotFoundError, version

from .import_guard import check_import_order

check_import_order()  # before torchvision/timm: see import_guard

from . import encoders  # noqa: E402  # registers every zoo encoder (timm-style: no lazy registry import)
from .cfg import EncoderCfg, PreprocessCfg, Source  # noqa: E402
from .encoder import Encoder, ResNetEncoder  # noqa: E402
from .errors import (  # noqa: E402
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
from .io import hindex_home, is_offline  # noqa: E402
from .load import load_encoder  # noqa: E402
from .registry import get_entry, list_encoders  # noqa: E402

DISTRIBUTION = "hindex-dex"
"""The name on the package index (``pip install hindex-dex``); ``hindex`` there is another project."""

try:
    __version__ = version(DISTRIBUTION)
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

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
    "hindex_home",
    "is_offline",
    "list_encoders",
    "load_encoder",
]
