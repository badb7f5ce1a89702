"""Reading untrusted checkpoints safely and writing our own artifacts atomically.

Foreign pickles are only ever opened with ``torch.load(weights_only=True)``; our own
files are safetensors with JSON-able string metadata, written via fsync + rename so a
crash never leaves a half-written file under the final name.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import struct
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save as safetensors_save

from .errors import UnsafeCheckpointError

# MAE-style training scripts store their argparse options next to the weights; an
# ``argparse.Namespace`` only carries plain attributes, so it is safe to rebuild.
_EXTRA_SAFE_GLOBALS: list[Any] = [argparse.Namespace]


def file_digest(path: str | os.PathLike[str], algorithm: str = "sha256") -> str:
    """Hex digest of a file, streamed in 1 MiB chunks."""
    h = hashlib.new(algorithm)
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def digest_matches(actual: str, expected: str) -> bool:
    """True if ``expected`` (a full digest or a published prefix of one) matches ``actual``."""
    expected = expected.lower()
    return len(expected) >= 8 and actual.lower().startswith(expected)


def is_safetensors(path: str | os.PathLike[str]) -> bool:
    """Whether a file starts like a safetensors file (u64 header length, then a JSON object)."""
    try:
        with open(path, "rb") as f:
            head = f.read(9)
    except OSError:
        return False
    if len(head) < 9:
        return False
    (n,) = struct.unpack("<Q", head[:8])
    return 2 <= n <= os.path.getsize(path) - 8 and head[8:9] == b"{"


def load_torch_checkpoint(path: str | os.PathLike[str]) -> Any:
    """Load a foreign ``torch.save`` file without executing code from it.

    Raises ``UnsafeCheckpointError`` if the pickle needs anything beyond tensors,
    containers and primitive types (a crafted file that would run code is refused here).
    """
    try:
        with torch.serialization.safe_globals(_EXTRA_SAFE_GLOBALS):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise UnsafeCheckpointError(
            f"refusing to load {path}: it is not a plain tensor checkpoint "
            f"(torch.load(weights_only=True) said: {str(exc).splitlines()[0]}). "
            "hindex never unpickles arbitrary objects; if you trust the file, re-save its "
            "state dict with torch.save(state_dict, path) and load that instead."
        ) from exc
    except (RuntimeError, EOFError, OSError) as exc:
        raise UnsafeCheckpointError(
            f"{path} could not be read as a torch checkpoint (truncated or not a checkpoint?): {exc}"
        ) from exc


def read_safetensors(path: str | os.PathLike[str]) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and string metadata of a safetensors file (CPU)."""
    tensors: dict[str, torch.Tensor] = {}
    with safe_open(str(path), framework="pt", device="cpu") as f:
        meta = dict(f.metadata() or {})
        for key in f.keys():  # noqa: SIM118 (safe_open is not a Mapping)
            tensors[key] = f.get_tensor(key)
    return tensors, meta


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def save_safetensors_atomic(
    path: str | os.PathLike[str],
    tensors: Mapping[str, torch.Tensor],
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Save tensors as safetensors atomically; non-string metadata values are JSON-encoded."""
    meta = {k: v if isinstance(v, str) else json.dumps(v) for k, v in (metadata or {}).items()}
    blob = safetensors_save({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, metadata=meta)
    return atomic_write_bytes(path, blob)


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write a JSON document atomically (pretty-printed, sorted keys)."""
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def flatten_optimizer(opt: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """An optimiser's state as (tensors for safetensors, JSON-able rest) for a checkpoint."""
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for idx, state in sd["state"].items():
        for k, v in state.items():
            if isinstance(v, torch.Tensor):
                tensors[f"{prefix}.{idx}.{k}"] = v
            else:
                scalars[f"{idx}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def unflatten_optimizer(
    opt: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any], prefix: str
) -> None:
    """Restore what ``flatten_optimizer`` wrote into ``opt``."""
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith(prefix + "."):
            idx, name = key[len(prefix) + 1 :].split(".", 1)
            state.setdefault(int(idx), {})[name] = v
    for key, v in meta["scalars"].items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
