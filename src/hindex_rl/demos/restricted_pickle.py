"""Read the original hand_dapg ``*_demos.pickle`` files without running code from them.

Those pickles hold only lists, dicts and numpy arrays; the unpickler below rebuilds
exactly those and refuses every other global, so a crafted file cannot execute anything.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from hindex_repr.errors import DataError, UnsafeCheckpointError


def _numpy_global(module: str, name: str) -> Any:
    from numpy._core import multiarray  # numpy >= 2; numpy.core is a deprecated alias

    return getattr(multiarray, name)


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in (("numpy", "ndarray"), ("numpy", "dtype")):
            return getattr(np, name)
        if module in ("numpy.core.multiarray", "numpy._core.multiarray") and name in (
            "_reconstruct",
            "scalar",
        ):
            return _numpy_global(module, name)
        if (module, name) == ("_codecs", "encode"):
            # protocol-2 pickles rebuild bytes as codecs.encode(str, "latin1"): data only
            import codecs

            return codecs.encode
        raise pickle.UnpicklingError(
            f"refusing to unpickle global {module}.{name}: hand_dapg demo files contain only "
            "numpy arrays, dicts and lists"
        )

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("refusing a pickle with persistent ids")


def load_demo_pickle(path: str | Path) -> Any:
    """Unpickle a hand_dapg demo file, allowing only numpy arrays, dicts, lists and scalars.

    A file that asks for anything else raises ``UnsafeCheckpointError``; a truncated or
    non-pickle file raises ``DataError``; both name the file.
    """

    data = Path(path).read_bytes()
    try:
        return _NumpyOnlyUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as exc:
        if "refusing" in str(exc):
            raise UnsafeCheckpointError(f"{path}: {exc}") from None
        raise DataError(f"{path} is not a readable pickle ({exc}): truncated or another kind of file") from None
    except (EOFError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise DataError(f"{path} is not a readable hand_dapg pickle ({type(exc).__name__}: {exc})") from None
