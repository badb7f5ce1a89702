"""``load_encoder``: one call from a name to a ready, eval-mode encoder."""

from __future__ import annotations

import os
from typing import Literal

import torch

from .encoder import Encoder, ResNetEncoder
from .errors import WeightsNotFoundError
from .registry import get_entry
from .weights import Weights, resolve_official, strict_load, weights_from_file

WeightsArg = Literal["official"] | str | os.PathLike[str] | None


def load_encoder(
    name: str,
    weights: WeightsArg = "official",
    *,
    device: torch.device | str | None = None,
) -> Encoder:
    """Build a zoo encoder and load its weights.

    Args:
        name: one of ``list_encoders()`` (case-insensitive; a few aliases are accepted).
        weights: ``"official"`` resolves the upstream checkpoint (local cache, then the
            Hugging Face hub, then the official URL), verifies its checksum and caches a
            converted safetensors copy under ``$HINDEX_HOME``. A path loads a local file in
            the upstream layout or in hindex's safetensors layout (detected). ``None`` gives
            random weights, flagged by ``encoder.pretrained is False`` and in ``repr``.
        device: where to put the encoder (default CPU).

    Returns:
        The encoder in ``eval()`` mode with gradients disabled.
    """
    entry = get_entry(name)
    cfg = entry.cfg
    trunk = entry.build(cfg)
    loaded: Weights | None
    if weights is None:
        loaded = None
    elif isinstance(weights, str) and weights == "official":
        if "{task}" in "".join(s.file_name for s in cfg.sources):
            raise WeightsNotFoundError(
                f"{cfg.name!r} has per-task weights and no single official checkpoint: pass "
                f"weights='/path/to/{{task}}.pth' (the H-InDex stage-2 release, "
                f"{cfg.sources[0].location}); for the stage-1 representation use "
                "load_encoder('frankmocap_hand')"
            )
        loaded = resolve_official(entry)
    elif isinstance(weights, str | os.PathLike):
        loaded = weights_from_file(entry, weights)
    else:
        raise TypeError(f"weights must be 'official', a file path or None, not {type(weights).__name__}")

    if loaded is not None:
        strict_load(trunk, loaded.state_dict, what=f"{cfg.name} weights ({loaded.origin})")
    cls = ResNetEncoder if cfg.spatial else Encoder
    enc = cls(
        cfg,
        trunk,
        pretrained=loaded is not None,
        weights_sha256=loaded.sha256 if loaded else None,
        weights_origin=loaded.origin if loaded else "random initialisation",
    )
    enc.requires_grad_(False)
    return enc.to(device or "cpu").eval()
