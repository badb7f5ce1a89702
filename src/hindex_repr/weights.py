"""Finding, verifying and converting checkpoints: local cache, then Hugging Face hub, then URL.

An upstream file is verified against its published digest, converted once into our
safetensors layout (the trunk's own key names) and cached under ``$HINDEX_HOME``; nothing
is fetched at import time, and offline runs get an error naming the file and where to put it.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from .cfg import EncoderCfg, Source
from .downloads import DownloadError, download_url, host_reachable, url_host
from .errors import CheckpointLayoutError, ChecksumError, DataError, WeightsNotFoundError
from .io import (
    FORMAT_KEY,
    atomic_write_json,
    digest_matches,
    file_digest,
    hindex_home,
    is_offline,
    is_safetensors,
    read_json,
)
from .registry import EncoderEntry
from .tensors import load_torch_checkpoint, read_safetensors, save_safetensors_atomic
from .version import __version__

ENCODER_FORMAT = "encoder"


def download_path(cfg: EncoderCfg | str, source: Source) -> Path:
    """Where an upstream file is (or should be) kept: ``$HINDEX_HOME/downloads/<name>/<file>``."""
    name = cfg if isinstance(cfg, str) else cfg.name
    return hindex_home() / "downloads" / name / source.file_name


def converted_path(cfg: EncoderCfg) -> Path:
    """The converted safetensors copy of an encoder's official weights."""
    return hindex_home() / "encoders" / f"{cfg.name}.safetensors"


@dataclass(frozen=True)
class Weights:
    """A trunk state dict ready for a strict load, with its provenance."""

    state_dict: dict[str, torch.Tensor]
    sha256: str
    """sha256 of the upstream file the tensors came from (stable across our conversions)."""
    origin: str


# --- verification -------------------------------------------------------------------------


def verify_file(path: Path, source: Source | None) -> str:
    """Check ``path`` against ``source``'s published digest; return the file's sha256.

    Raises ``ChecksumError`` naming expected and actual digests.
    """
    sha256 = file_digest(path, "sha256")
    if source is None or source.checksum is None:
        return sha256
    algo, expected = source.checksum
    actual = sha256 if algo == "sha256" else file_digest(path, algo)
    if not digest_matches(actual, expected):
        raise ChecksumError(
            f"{path} failed its {algo} check: expected {expected}, got {actual}. The file is "
            f"corrupt, truncated or a different release; delete it and download it again from "
            f"{source.describe()}."
        )
    return sha256


# --- loading files -------------------------------------------------------------------------


def strict_load(trunk: nn.Module, state_dict: dict[str, torch.Tensor], *, what: str) -> None:
    """``load_state_dict(strict=True)`` with an error listing every missing/unexpected key."""
    result = trunk.load_state_dict(state_dict, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise CheckpointLayoutError(
            f"{what} does not match the architecture: {len(result.missing_keys)} missing keys "
            f"{result.missing_keys[:10]}, {len(result.unexpected_keys)} unexpected keys "
            f"{result.unexpected_keys[:10]}"
        )


def weights_from_file(entry: EncoderEntry, path: str | os.PathLike[str]) -> Weights:
    """Read a local checkpoint in the upstream layout or in our safetensors layout (detected)."""
    path = Path(path).expanduser()
    if path.is_dir():
        raise WeightsNotFoundError(f"weights path {path} is a folder; pass the checkpoint file inside it")
    if not path.is_file():
        raise WeightsNotFoundError(f"weights file {path} does not exist")
    cfg = entry.cfg
    if is_safetensors(path):
        tensors, meta = read_safetensors(path)
        fmt = meta.get(FORMAT_KEY)
        if fmt == ENCODER_FORMAT:
            if meta.get("hindex.encoder") != cfg.name:
                raise CheckpointLayoutError(
                    f"{path} holds weights for encoder {meta.get('hindex.encoder')!r}, not "
                    f"{cfg.name!r}; load it with load_encoder({meta.get('hindex.encoder')!r}, ...)"
                )
            sha = meta.get("hindex.source_sha256") or file_digest(path)
            return Weights(tensors, sha, f"converted file {path}")
        if fmt is not None:
            raise CheckpointLayoutError(
                f"{path} is a hindex {fmt!r} file, not encoder weights"
                + ("; pass it as adapter=... instead" if fmt == "adapter" else "")
            )
        sha = file_digest(path)
        return Weights(entry.filter_checkpoint(tensors), sha, f"safetensors state dict {path}")
    sha = file_digest(path)
    official = next((s for s in cfg.sources if s.sha256 and digest_matches(sha, s.sha256)), None)
    origin = f"official file {path} (sha256 verified)" if official else f"local file {path}"
    return Weights(entry.filter_checkpoint(load_torch_checkpoint(path)), sha, origin)


def convert_and_cache(entry: EncoderEntry, raw: Path, sha256: str) -> Weights:
    """Filter an upstream file, check it loads strictly, and cache it as safetensors."""
    sd = entry.filter_checkpoint(load_torch_checkpoint(raw))
    trunk = entry.build(entry.cfg)
    strict_load(trunk, sd, what=f"{raw}")
    save_converted(entry.cfg, trunk.state_dict(), converted_path(entry.cfg), sha256, raw.name)
    return Weights(sd, sha256, f"official file {raw}")


def save_converted(
    cfg: EncoderCfg, state_dict: dict[str, torch.Tensor], dst: Path, sha256: str, source_name: str
) -> Path:
    """Write a trunk state dict in our layout, recording which upstream file it came from."""

    path = save_safetensors_atomic(
        dst,
        state_dict,
        {
            FORMAT_KEY: ENCODER_FORMAT,
            "hindex.encoder": cfg.name,
            "hindex.architecture": cfg.architecture,
            "hindex.source_file": source_name,
            "hindex.source_sha256": sha256,
            "hindex.version": __version__,
        },
    )
    atomic_write_json(
        path.with_suffix(".json"),
        {"encoder": cfg.name, "sha256": file_digest(path), "source_file": source_name, "source_sha256": sha256},
    )
    return path


# --- resolving the official checkpoint --------------------------------------------------------


def resolve_official(entry: EncoderEntry) -> Weights:
    """Official weights for ``entry``: converted cache, downloads cache, hub, then URL.

    Raises ``WeightsNotFoundError`` listing every place tried and where to put the file.
    """
    cfg = entry.cfg
    cached = converted_path(cfg)
    if cached.is_file():
        why = _converted_cache_problem(cached, cfg)
        if why is None:
            tensors, meta = read_safetensors(cached)
            return Weights(tensors, meta["hindex.source_sha256"], f"cache {cached} (sha256 verified)")
        warnings.warn(
            f"ignoring the converted weights {cached}: {why}; converting again from the upstream file", stacklevel=2
        )

    raw, sha = fetch_file(cfg.name, cfg.sources)
    return convert_and_cache(entry, raw, sha)


def _converted_cache_problem(path: Path, cfg: EncoderCfg) -> str | None:
    """Why a converted-cache file cannot be trusted, or None: its bytes must match the digest
    recorded beside it when the library converted it."""
    record = path.with_suffix(".json")
    if not record.is_file():
        return f"it has no {record.name} (it was not converted by hindex)"
    try:
        doc = read_json(record, what="conversion record")
    except DataError as exc:
        return str(exc)
    if doc.get("encoder") != cfg.name:
        return f"it was converted for {doc.get('encoder')!r}, not {cfg.name!r}"
    actual = file_digest(path)
    if actual != doc.get("sha256"):
        return f"its sha256 {actual[:12]}... differs from the {str(doc.get('sha256'))[:12]}... recorded at conversion"
    return None


def fetch_file(name: str, sources: tuple[Source, ...]) -> tuple[Path, str]:
    """A verified local copy of a file from ``sources``: ``downloads/<name>/`` cache, hub, URL.

    Returns ``(path, sha256)``. Raises ``ChecksumError`` for a corrupt file and
    ``WeightsNotFoundError`` listing every place tried and where to put the file.
    """
    tried: list[str] = []
    for source in sources:
        raw = download_path(name, source)
        if raw.is_file():
            return raw, verify_file(raw, source)
        if source.kind == "hub":
            endpoint = os.environ.get("HF_ENDPOINT", "https://huggingface.co")
            host = url_host(endpoint)
            no_net = not is_offline() and not host_reachable(endpoint)
            path = _try_hub(source, tried, local_only=is_offline() or no_net)
            if path is not None:
                return path, verify_file(path, source)
            if no_net:
                tried[-1] += f" (no network: {host} unreachable)"
        elif source.kind == "url":
            if is_offline():
                tried.append(f"{source.describe()}: skipped (offline)")
                continue
            if not host_reachable(source.location):
                tried.append(f"{source.describe()}: no network ({url_host(source.location)} unreachable)")
                continue
            try:
                return raw, download_url(source.location, raw, source)
            except DownloadError as exc:
                tried.append(f"{source.describe()}: {exc}")
        else:
            tried.append(f"{source.describe()}: needs a manual download")
    raise WeightsNotFoundError(_not_found_message(name, sources, tried))


def _try_hub(source: Source, tried: list[str], *, local_only: bool) -> Path | None:
    from huggingface_hub import hf_hub_download

    try:
        return Path(
            hf_hub_download(
                repo_id=source.location,
                filename=source.filename or "pytorch_model.bin",
                revision=source.revision,
                local_files_only=local_only,
            )
        )
    except Exception as exc:  # network, auth, offline mode: fall through to the next source
        tried.append(f"{source.describe()}: {type(exc).__name__}: {str(exc).splitlines()[0]}")
        return None


def _not_found_message(name: str, sources: tuple[Source, ...], tried: list[str]) -> str:
    where = "\n".join(f"  - {s.describe()}  ->  save as {download_path(name, s)}" for s in sources)
    attempts = "\n".join(f"  * {t}" for t in tried) or "  * (no sources)"
    return (
        f"no weights found for {name!r}.\nTried:\n{attempts}\n"
        f"Get the official file from one of:\n{where}\n"
        f"or pass weights='/path/to/file' (e.g. load_encoder({name!r}, weights=...)), or weights=None for a "
        f"random-weight encoder. (Cache root: $HINDEX_HOME = {hindex_home()})"
    )
