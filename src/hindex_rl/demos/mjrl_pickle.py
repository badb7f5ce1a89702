"""Read mjrl's pickled ``MLP`` policies (the DexMV experts) without mjrl, torch classes or code.

dexmv-sim ships its experts as ``pickle.dump`` of an ``mjrl.policies.gaussian_mlp.MLP``: a plain
pickle whose tensors are reduced through ``torch._utils._rebuild_tensor_v2`` over storages
serialised with ``torch.storage._load_from_bytes`` (torch's legacy, pre-zip format). This
reader resolves only those three functions, ``collections.OrderedDict`` and numpy's array
reconstruction; every other class (mjrl's, ``torch.nn``'s) becomes an inert record of its
attributes, so no code from the file runs. ``expert_arrays`` returns the arrays of the
pickle-free ``experts/<task>.npz`` layout (``fc{i}_weight`` ...).
"""

from __future__ import annotations

import collections
import io
import os
import pickle
import struct
from typing import Any

import numpy as np

from hindex_repr.errors import DataError

_STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class Record:
    """An instance of a class the file names but this reader never imports."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def __getitem__(self, key: str) -> Any:
        return self.state[key]


def _record_class(module: str, name: str) -> type:
    return type(name, (Record,), {"__module__": f"stub.{module}"})


def _legacy_storage(data: bytes) -> np.ndarray:
    """One storage in torch's legacy ``torch.save`` format: magic, protocol, sys info, the
    record pickle (its persistent id names the storage type), the key list, then for each key an
    int64 element count and the raw little-endian elements."""
    f = io.BytesIO(data)
    for _ in range(3):
        _Plain(f).load()  # magic number, protocol version, sys info
    found: list[tuple[str, Any, int]] = []

    class Records(_Plain):
        def persistent_load(self, pid: Any) -> Any:
            if not (isinstance(pid, tuple) and pid and pid[0] == "storage"):
                raise DataError(f"unexpected persistent id {pid!r} in a legacy torch storage")
            _, storage_type, key, _location, numel = pid[:5]
            found.append((key, storage_type, int(numel)))
            return key

    Records(f).load()
    keys = _Plain(f).load()
    if len(found) != 1 or keys != [found[0][0]]:
        raise DataError(f"expected one storage in a legacy torch blob, found {len(found)} ({keys})")
    _, dtype, numel = found[0]
    (count,) = struct.unpack("<q", f.read(8))
    if count != numel:
        raise DataError(f"legacy torch storage says {count} elements, its record {numel}")
    raw = f.read(count * np.dtype(dtype).itemsize)
    return np.frombuffer(raw, dtype=np.dtype(dtype).newbyteorder("<")).copy()


def _rebuild_tensor(storage: np.ndarray, offset: int, size: tuple, stride: tuple, *_: Any) -> np.ndarray:
    item = storage.itemsize
    view = np.lib.stride_tricks.as_strided(storage[offset:], shape=size, strides=[s * item for s in stride])
    return np.array(view)


def _rebuild_parameter(data: np.ndarray, *_: Any) -> np.ndarray:
    return data


_MULTIARRAY = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray
_SAFE: dict[tuple[str, str], Any] = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("torch.storage", "_load_from_bytes"): _legacy_storage,
    **{(m, "_reconstruct"): _MULTIARRAY._reconstruct for m in ("numpy.core.multiarray", "numpy._core.multiarray")},
    **{(m, "scalar"): _MULTIARRAY.scalar for m in ("numpy.core.multiarray", "numpy._core.multiarray")},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}
"""The only globals a file may name that resolve to something callable (all build data)."""


class _Plain(pickle.Unpickler):
    """Resolves only ``_SAFE``'s data-building globals; anything else becomes a ``Record``."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _SAFE:
            return _SAFE[(module, name)]
        if module == "torch" and name in _STORAGE_DTYPES:
            return _STORAGE_DTYPES[name]
        if module == "builtins" and name in ("set", "frozenset", "complex"):
            return {"set": set, "frozenset": frozenset, "complex": complex}[name]
        return _record_class(module, name)


def read_mjrl_pickle(path: str | os.PathLike[str]) -> Record:
    """The pickled policy as nested ``Record`` / dict / numpy objects."""
    try:
        with open(path, "rb") as f:
            obj = _Plain(f).load()
    except (pickle.UnpicklingError, EOFError, struct.error, ValueError, TypeError) as exc:
        raise DataError(f"{path} is not a readable mjrl policy pickle ({type(exc).__name__}: {exc})") from exc
    if not isinstance(obj, Record):
        raise DataError(f"{path} holds a {type(obj).__name__}, not an mjrl policy")
    return obj


def expert_arrays(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """An mjrl ``MLP`` pickle as the arrays of ``experts/<task>.npz`` (``fc{i}_weight`` ...)."""
    policy = read_mjrl_pickle(path)
    state = policy.state
    net = state["model"].state
    layers = [k for k in net["_modules"] if k.startswith("fc")]
    if not layers:
        raise DataError(f"{path}: the policy network has no fc layers ({list(net['_modules'])})")
    out: dict[str, np.ndarray] = {}
    for name in layers:
        params = net["_modules"][name].state["_parameters"]
        out[f"{name}_weight"] = np.asarray(params["weight"], np.float32)
        out[f"{name}_bias"] = np.asarray(params["bias"], np.float32)
    for key in ("in_shift", "in_scale", "out_shift", "out_scale"):
        value = net.get(key, net["_buffers"].get(key) if "_buffers" in net else None)
        out[key] = np.asarray(value, np.float32)
    out["log_std"] = np.asarray(state["log_std"], np.float32)
    out["log_std_val"] = np.asarray(state["log_std_val"], np.float64)
    out["obs_dim"] = np.asarray(int(state["n"]))
    out["act_dim"] = np.asarray(int(state["m"]))
    out["hidden_sizes"] = np.asarray([out[f"{n}_weight"].shape[0] for n in layers[:-1]])
    out["min_log_std"] = np.asarray(float(state["min_log_std"]))
    out["activation"] = np.asarray("tanh")  # MuNet: tanh after every layer but the last
    return out
