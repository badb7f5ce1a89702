"""hindex's public I/O: the one place files are read, written, verified and downloaded.

- Foreign pickles are only ever opened with ``torch.load(weights_only=True)``.
- Our own files are safetensors with string metadata (``FORMAT_KEY`` names what a file is),
  or JSON, written via a temporary file + fsync + rename, so a crash never leaves a
  half-written file under the final name. The same tensors and metadata give the same bytes.
- Downloads stream to a temporary file and are verified before the rename.
- The demo-video format (``write_video_dataset`` / ``read_video_dataset``) is defined here
  once: ``hindex_rl`` writes it, stage 2 reads it.

``hindex_rl`` uses only this module (and the other public ``hindex_repr`` modules).
"""

from __future__ import annotations

import argparse
import hashlib
import io as _io
import json
import os
import pickle
import struct
import tempfile
import urllib.error
import urllib.request
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save as safetensors_save
from tqdm.auto import tqdm

from .errors import ChecksumError, DataError, UnsafeCheckpointError

if TYPE_CHECKING:
    from .cfg import Source

FORMAT_KEY = "hindex.format"
"""Metadata key naming what a hindex safetensors file holds (``encoder``, ``adapter``, ...)."""
_TRUTHY = {"1", "true", "yes", "on"}


def hindex_home() -> Path:
    """Root of hindex's cache: ``$HINDEX_HOME``, default ``~/.cache/hindex``."""
    return Path(os.environ.get("HINDEX_HOME", Path.home() / ".cache" / "hindex")).expanduser()


def is_offline() -> bool:
    """True when ``HF_HUB_OFFLINE`` or ``HINDEX_OFFLINE`` is set: no network access is tried."""
    return any(os.environ.get(v, "").strip().lower() in _TRUTHY for v in ("HF_HUB_OFFLINE", "HINDEX_OFFLINE"))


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


def save_safetensors_atomic(
    path: str | os.PathLike[str],
    tensors: Mapping[str, torch.Tensor],
    metadata: Mapping[str, Any] | None = None,
) -> Path:
    """Save tensors as safetensors atomically; non-string metadata values are JSON-encoded."""
    meta = {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in (metadata or {}).items()}
    blob = safetensors_save({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, metadata=meta)
    return atomic_write_bytes(path, canonical_safetensors(blob))


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs: Any) -> tuple[Any, Any]:
    """(figure, axes) without pyplot, so writing plots never changes a notebook's backend."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def atomic_savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Save a matplotlib figure as PNG atomically (a killed write leaves no 0-byte image)."""
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


def atomic_save_image(image: Any, path: str | os.PathLike[str]) -> Path:
    """Save a PIL image (or a uint8 HxWx3 array) as PNG atomically."""
    if isinstance(image, np.ndarray):
        from PIL import Image

        image = Image.fromarray(image)
    buf = _io.BytesIO()
    image.save(buf, format="png")
    return atomic_write_bytes(path, buf.getvalue())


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


def read_json(path: str | os.PathLike[str], *, what: str = "JSON file") -> Any:
    """A JSON document; a missing or malformed file raises ``DataError`` naming it."""
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise DataError(f"{what} {p} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError, IsADirectoryError) as exc:
        raise DataError(f"{what} {p} is not valid JSON ({exc}); it is corrupt or another kind of file") from exc


# --- downloads --------------------------------------------------------------------------------


def download_url(url: str, dst: Path, source: Source | None = None, timeout: float = 60) -> str:
    """Stream ``url`` to ``dst`` with a progress bar, verifying before the final rename.

    Returns the file's sha256. A failed checksum deletes the partial file and raises
    ``ChecksumError``; nothing is left under ``dst``.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".part", dir=dst.parent)
    tmp = Path(tmp_name)
    os.fchmod(fd, 0o644)
    algo = source.checksum[0] if source is not None and source.checksum else "sha256"
    hashers: dict[str, Any] = {"sha256": hashlib.sha256()}
    hashers.setdefault(algo, hashlib.new(algo))
    try:
        try:
            req = urllib.request.Request(url, headers={"User-Agent": "hindex"})
            with os.fdopen(fd, "wb") as f, urllib.request.urlopen(req, timeout=timeout) as resp:
                total = int(resp.headers.get("Content-Length") or 0) or None
                with tqdm(total=total, unit="B", unit_scale=True, desc=dst.name, leave=False) as bar:
                    for chunk in iter(lambda: resp.read(1 << 20), b""):
                        f.write(chunk)
                        for h in hashers.values():
                            h.update(chunk)
                        bar.update(len(chunk))
                f.flush()
                os.fsync(f.fileno())
        except (urllib.error.URLError, OSError) as exc:  # no network, DNS, HTTP status, timeout
            from .errors import DownloadError

            why = getattr(exc, "reason", None) or getattr(exc, "strerror", None) or exc
            raise DownloadError(f"cannot download {url} ({why}); check the network, or fetch it elsewhere") from None
        if source is not None and source.checksum is not None:
            expected = source.checksum[1]
            actual = hashers[algo].hexdigest()
            if not digest_matches(actual, expected):
                raise ChecksumError(
                    f"download of {url} failed its {algo} check: expected {expected}, got "
                    f"{actual}; the partial file was deleted, nothing was cached"
                )
        os.replace(tmp, dst)
    finally:
        tmp.unlink(missing_ok=True)
    return hashers["sha256"].hexdigest()


_REACHABLE: dict[tuple[str, int], bool] = {}


def host_reachable(url: str, timeout: float = 3.0) -> bool:
    """Whether a TCP connection to ``url``'s host and port opens within ``timeout`` s (cached
    per process). Downloads ask first, so a machine without network fails in seconds instead
    of after a client's retries."""
    from urllib.parse import urlparse

    u = urlparse(url)
    if not u.hostname:
        return False
    key = (u.hostname, u.port or (443 if u.scheme == "https" else 80))
    if key not in _REACHABLE:
        import socket

        try:
            socket.create_connection(key, timeout=timeout).close()
            _REACHABLE[key] = True
        except OSError:
            _REACHABLE[key] = False
    return _REACHABLE[key]


def url_host(url: str) -> str | None:
    """The host name of a URL."""
    from urllib.parse import urlparse

    return urlparse(url).hostname


DownloadError = (urllib.error.URLError, OSError, TimeoutError)
"""What a failed download raises (besides ``ChecksumError``): catch these to fall back."""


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
