"""Encoders from outside the zoo, so users benchmark their own beside the paper's five.

- ``timm:<model>``: any timm model, features = its pooled output (``num_classes=0``);
  official weights from the model's timm pretrained cfg (its Hugging Face repository, then its
  release URL) through hindex's cache, checksum and offline rules; preprocessing from the same
  cfg (input size, crop fraction, interpolation, mean/std).
- ``pkg.module:factory``: a callable returning an ``Encoder``, or an ``nn.Module`` that has a
  ``preprocess`` callable (uint8 frames -> input tensor); its ``feature_dim`` is probed when
  absent. Whether it is pretrained is what its ``pretrained`` attribute says (unknown if none).

``load_encoder`` sends any name with a ``:`` here.
"""

from __future__ import annotations

import importlib
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .cfg import EncoderCfg, PreprocessCfg, Source
from .encoder import Encoder
from .errors import CheckpointLayoutError, ConfigError, UnknownEncoderError
from .names import EncoderName, parse_encoder_name


def is_external(name: str) -> bool:
    """Whether ``name`` names an encoder outside the zoo (``timm:...`` or ``module:factory``)."""
    return parse_encoder_name(name).external


def load_external(
    name: str | EncoderName, weights: Any = "official", *, device: torch.device | str | None = None
) -> Encoder:
    """The encoder ``name`` names (as given, or already parsed); ``weights``: ``"official"``, a
    file path or None (random)."""
    parsed = name if isinstance(name, EncoderName) else parse_encoder_name(name)
    name = parsed.text
    if parsed.kind == "timm":
        enc = _timm_encoder(parsed.target, weights)
    elif parsed.kind == "factory":
        enc = _factory_encoder(name, parsed.module, parsed.factory)
    else:
        raise UnknownEncoderError(f"encoder {name!r} is a zoo name: load it with load_encoder")
    enc.requires_grad_(False)
    return enc.to(device or "cpu").eval()


# --- timm --------------------------------------------------------------------------------------


def timm_cfg(model_name: str) -> EncoderCfg:
    """The hindex ``EncoderCfg`` of a timm model: sources and preprocessing from its pretrained cfg."""
    import timm

    if not timm.is_model(model_name):
        close = timm.list_models(f"*{model_name.split('.')[0][:6]}*")[:5]
        raise UnknownEncoderError(f"timm has no model {model_name!r}" + (f"; similar: {close}" if close else ""))
    model = timm.create_model(model_name, pretrained=False, num_classes=0)
    pc = model.pretrained_cfg
    size = int(pc.get("input_size", (3, 224, 224))[-1])
    crop_pct = float(pc.get("crop_pct") or 0.875)
    interp = pc.get("interpolation", "bilinear")
    sources = []
    if pc.get("hf_hub_id"):
        sources += [
            Source("hub", pc["hf_hub_id"], filename="model.safetensors"),
            Source("hub", pc["hf_hub_id"], filename="pytorch_model.bin"),
        ]
    if pc.get("url"):
        digest = re.search(r"-([0-9a-f]{8,64})\.(?:pth|pt|bin)$", pc["url"])  # hub-style sha256 prefix
        sources.append(Source("url", pc["url"], sha256=digest.group(1) if digest else None))
    return EncoderCfg(
        name=f"timm:{model_name}",
        architecture=model_name,
        feature_dim=int(model.num_features),
        input_size=size,
        sources=tuple(sources),
        license=str(pc.get("license", "see the timm model card")),
        preprocess=PreprocessCfg(
            resize=round(size / crop_pct),
            crop=size,
            interpolation="bicubic" if interp == "bicubic" else "bilinear",
            mean=tuple(pc.get("mean", (0.485, 0.456, 0.406))),
            std=tuple(pc.get("std", (0.229, 0.224, 0.225))),
        ),
        notes=f"timm {model_name}; pooled features (num_classes=0); classifier {pc.get('classifier')!r} dropped",
    )


def _timm_encoder(model_name: str, weights: Any) -> Encoder:
    import timm

    from .io import file_digest, is_safetensors
    from .tensors import load_torch_checkpoint, read_safetensors
    from .weights import fetch_file

    cfg = timm_cfg(model_name)
    model = timm.create_model(model_name, pretrained=False, num_classes=0)
    if weights is None:
        return Encoder(cfg, model, pretrained=False, weights_origin="random initialisation")
    if weights == "official":
        if not cfg.sources:
            raise ConfigError(f"timm model {model_name!r} has no published weights; pass weights=None or a file")
        path, sha = fetch_file(cfg.name.replace(":", "_"), cfg.sources)
        origin = f"timm pretrained cfg file {path}"
    else:
        path = Path(os.fspath(weights)).expanduser()
        sha, origin = file_digest(path), f"local file {path}"
    sd = read_safetensors(path)[0] if is_safetensors(path) else load_torch_checkpoint(path)
    if isinstance(sd, dict) and isinstance(sd.get("state_dict"), dict):
        sd = sd["state_dict"]
    head = str(model.pretrained_cfg.get("classifier") or "")
    own = model.state_dict()
    dropped = [k for k in sd if k not in own and head and k.startswith(head)]
    sd = {k: v for k, v in sd.items() if k not in dropped}
    result = model.load_state_dict(sd, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise CheckpointLayoutError(
            f"{path} does not fit timm {model_name!r}: missing {result.missing_keys[:8]}, unexpected "
            f"{result.unexpected_keys[:8]}"
        )
    return Encoder(cfg, model, pretrained=True, weights_sha256=sha, weights_origin=origin)


# --- module:factory ----------------------------------------------------------------------------


class ModuleEncoder(Encoder):
    """A user's ``nn.Module`` with its own ``preprocess``, behind the ``Encoder`` interface."""

    def __init__(self, cfg: EncoderCfg, module: nn.Module, preprocess: Callable[..., torch.Tensor], pretrained: Any):
        super().__init__(cfg, module, pretrained=bool(pretrained), weights_origin=f"factory {cfg.name}")
        self._preprocess = preprocess
        self.pretrained_known = pretrained is not None

    def preprocess(self, images: Any, **_: Any) -> torch.Tensor:
        return self._preprocess(images).to(self.device)


def _factory_encoder(name: str, module: str, attr: str) -> Encoder:
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise UnknownEncoderError(f"encoder {name!r}: cannot import {attr} from {module} ({exc})") from exc
    obj = factory()
    if isinstance(obj, Encoder):
        return obj
    if not isinstance(obj, nn.Module) or not callable(getattr(obj, "preprocess", None)):
        raise ConfigError(
            f"encoder factory {name!r} returned {type(obj).__name__}; it must return an hindex_repr.Encoder "
            "or an nn.Module with a preprocess(frames) method"
        )
    dim = getattr(obj, "feature_dim", None)
    if dim is None:
        with torch.inference_mode():
            dim = int(obj(obj.preprocess(np.zeros((1, 224, 224, 3), np.uint8))).reshape(1, -1).shape[1])
    cfg = EncoderCfg(name=name, architecture=type(obj).__name__, feature_dim=int(dim), input_size=224)
    return ModuleEncoder(cfg, obj, obj.preprocess, getattr(obj, "pretrained", None))
