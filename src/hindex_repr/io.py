"""hindex's core I/O, torch-free: atomic writes, JSON, digests, the cache root.

- Our own files are safetensors with string metadata (``FORMAT_KEY`` names what a file is),
  or JSON, written via a temporary file + fsync + rename, so a crash never leaves a
  half-written file under the final name. The same tensors and metadata give the same bytes.
- The rest of the I/O lives beside it, each module for one kind of file: ``tensors``
  (safetensors and foreign torch checkpoints, loaded only with ``weights_only=True``),
  ``downloads`` (verified streaming downloads), ``videos`` (the demo-video format ``hindex_rl``
  writes and stage 2 reads) and ``figures`` (atomic PNGs). This module imports neither torch
  nor numpy, so run folders, configs and errors are readable without the encoder stack.

The names that moved out are still importable from here (``hindex_repr.io.read_safetensors``).
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Any

from .errors import DataError

FORMAT_KEY = "hindex.format"
"""Metadata key naming what a hindex safetensors file holds (``encoder``, ``adapter``, ...)."""
_TRUTHY = {"1", "true", "yes", "on"}


def hindex_home() -> Path:
    """Root of hindex's cache: ``$HINDEX_HOME``, default ``~/.cache/hindex``."""
    return Path(os.environ.get("HINDEX_HOME", Path.home() / ".cache" / "hindex")).expanduser()


def is_offline() -> bool:
    """True when ``HF_HUB_OFFLINE`` or ``HINDEX_OFFLINE`` is set: no network access is tried."""
    return any(os.environ.get(v, "").strip().lower() in _TRUTHY for v in ("HF_HUB_OFFLINE", "HINDEX_OFFLINE"))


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


def canonical_safetensors(blob: bytes) -> bytes:
    """The same safetensors bytes with the JSON header's keys sorted.

    The serialiser keeps metadata in a hash map whose order varies between processes, so
    equal tensors and metadata could give different bytes (and digests); sorting fixes it.
    Tensor data offsets are relative to the data section, so only the header changes.
    """
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8 : 8 + n])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # keep the data section 8-byte aligned, as the format does
    return struct.pack("<Q", len(text)) + text + blob[8 + n :]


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


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write a JSON document atomically (pretty-printed, sorted keys)."""
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: str | os.PathLike[str], *, what: str = "JSON file") -> Any:
    """A JSON document; a missing or malformed file raises ``DataError`` naming it."""
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise DataError(f"{what} {p} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError, IsADirectoryError) as exc:
        raise DataError(f"{what} {p} is not valid JSON ({exc}); it is corrupt or another kind of file") from exc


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


_MOVED = {
    **dict.fromkeys(("load_torch_checkpoint", "read_safetensors", "tensors_digest", "save_safetensors_atomic",
                     "flatten_optimizer", "unflatten_optimizer"), "tensors"),
    **dict.fromkeys(("download_url", "host_reachable", "url_host", "DownloadError"), "downloads"),
    **dict.fromkeys(("new_figure", "atomic_savefig", "atomic_save_image"), "figures"),
    **dict.fromkeys(("VIDEO_FORMAT_KEY", "write_video_dataset", "read_video_dataset"), "videos"),
}  # fmt: skip


def __getattr__(name: str) -> Any:
    """The names that moved to ``tensors``, ``downloads``, ``figures`` and ``videos`` (PEP 562)."""
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(f"{__package__}.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
