"""Tensors on disk: our safetensors files (canonical bytes, atomic) and foreign torch checkpoints,
which are only ever opened with ``torch.load(weights_only=True)``."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save as safetensors_save

from .errors import DataError, UnsafeCheckpointError
from .io import atomic_write_bytes, canonical_safetensors

# MAE-style training scripts store their argparse options next to the weights; an
# ``argparse.Namespace`` only carries plain attributes, so it is safe to rebuild.
_EXTRA_SAFE_GLOBALS: list[Any] = [argparse.Namespace]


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
    except (RuntimeError, EOFError, OSError, KeyError, ValueError, IndexError, TypeError) as exc:
        raise DataError(
            f"{path} could not be read as a torch checkpoint (truncated or not a checkpoint?): "
            f"{type(exc).__name__}: {exc}"
        ) from exc


def read_safetensors(path: str | os.PathLike[str]) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and string metadata of a safetensors file (CPU).

    A file that is not valid safetensors (truncated, text, a folder) raises ``DataError``
    naming it, never the library's raw error.
    """
    p = Path(path)
    if p.is_dir():
        raise DataError(f"{p} is a folder, expected a .safetensors file")
    if not p.is_file():
        raise DataError(f"{p} does not exist (expected a .safetensors file)")
    tensors: dict[str, torch.Tensor] = {}
    try:
        with safe_open(str(p), framework="pt", device="cpu") as f:
            meta = dict(f.metadata() or {})
            for key in f.keys():  # noqa: SIM118 (safe_open is not a Mapping)
                tensors[key] = f.get_tensor(key)
    except Exception as exc:  # safetensors raises its own error types for bad headers/data
        raise DataError(
            f"{p} is not a readable safetensors file ({str(exc).splitlines()[0]}): truncated or "
            "another kind of file; delete it and write or download it again"
        ) from exc
    return tensors, meta


def tensors_digest(tensors: Mapping[str, torch.Tensor]) -> str:
    """sha256 over names, dtypes, shapes and bytes of a state dict (order-independent): the
    identity of weights that came from no file (random initialisation, a user's module)."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def save_safetensors_atomic(
    path: str | os.PathLike[str],
    tensors: Mapping[str, torch.Tensor],
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Save tensors as safetensors atomically; non-string metadata values are JSON-encoded."""
    meta = {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in (metadata or {}).items()}
    blob = safetensors_save({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, metadata=meta)
    return atomic_write_bytes(path, canonical_safetensors(blob))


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
