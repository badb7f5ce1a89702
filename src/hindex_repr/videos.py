"""The demo-video format, defined once: ``hindex_rl`` writes it, stage 2 reads it."""

from __future__ import annotations

import io as _io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DataError
from .io import atomic_write_bytes

# --- the demo-video format ----------------------------------------------------------------------

VIDEO_FORMAT_KEY = "num_episodes"
"""An npz is a hindex demo-video file when it holds this key."""


def write_video_dataset(
    path: str | os.PathLike[str], episodes: Sequence[Mapping[str, np.ndarray]], meta: Mapping[str, Any]
) -> Path:
    """Write episodes (each a dict of arrays holding at least ``frames`` uint8 (T, H, W, 3)) as
    one compressed npz, atomically: ``<key>_<i>`` per episode array, ``num_episodes``, ``meta``
    (JSON). Per-episode scalars such as ``success`` are given as 0-d arrays."""
    arrays: dict[str, np.ndarray] = {
        VIDEO_FORMAT_KEY: np.array(len(episodes)),
        "meta": np.array(json.dumps(dict(meta), sort_keys=True, default=str)),
    }
    for i, ep in enumerate(episodes):
        frames = ep.get("frames")
        if frames is None or frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            got = None if frames is None else (frames.shape, frames.dtype)
            raise DataError(f"episode {i}: frames must be uint8 (T, H, W, 3), got {got}")
        for k, v in ep.items():
            arrays[f"{k}_{i}"] = np.asarray(v)
    buf = _io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def read_video_dataset(
    path: str | os.PathLike[str], keys: Sequence[str] | None = None
) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
    """Episodes (dicts of arrays; only ``keys`` when given) and metadata of a demo-video file."""
    import zipfile

    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            if VIDEO_FORMAT_KEY not in z.files:
                raise DataError(f"{p} is not a hindex demo-video file (make one with `hindex-rl demos render`)")
            n = int(z[VIDEO_FORMAT_KEY])
            names = {f.rsplit("_", 1)[0] for f in z.files if f.rsplit("_", 1)[-1].isdigit()}
            want = [k for k in (keys or sorted(names))]
            missing = [k for k in want if f"{k}_0" not in z.files] if n else []
            if missing:
                raise DataError(f"{p} has no {missing} arrays (keys present: {sorted(names)})")
            episodes = [{k: z[f"{k}_{i}"] for k in want} for i in range(n)]
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(f"{p} is not a readable .npz file ({exc}): truncated or another kind of file") from exc
    return episodes, meta
