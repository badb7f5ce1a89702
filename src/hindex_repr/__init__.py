"""hindex_repr: the H-InDex encoder zoo, BatchNorm adapters and stage-2 adaptation.

>>> from hindex_repr import load_encoder
>>> enc = load_encoder("rrl", weights=None)   # random weights: enc.pretrained is False
>>> enc.encode(frames_uint8_nhwc).shape        # doctest: +SKIP
torch.Size([N, 2048])
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hindex")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .cfg import EncoderCfg, PreprocessCfg, Source
from .encoder import Encoder, ResNetEncoder
from .errors import (
    AdapterMismatchError,
    CheckpointLayoutError,
    ChecksumError,
    HindexError,
    UnknownEncoderError,
    UnsafeCheckpointError,
    WeightsNotFoundError,
)
from .load import load_encoder
from .registry import get_entry, list_encoders
from .weights import hindex_home

__all__ = [
    "AdapterMismatchError",
    "CheckpointLayoutError",
    "ChecksumError",
    "Encoder",
    "EncoderCfg",
    "HindexError",
    "PreprocessCfg",
    "ResNetEncoder",
    "Source",
    "UnknownEncoderError",
    "UnsafeCheckpointError",
    "WeightsNotFoundError",
    "__version__",
    "get_entry",
    "hindex_home",
    "list_encoders",
    "load_encoder",
]
