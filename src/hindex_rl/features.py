"""One small interface from environment observations to policy inputs.

``state``: the env's state vector. ``encoder:<name>``: any hindex_repr encoder's features of
the camera frame, concatenated with the 24-d proprioception (2048 + 24 = 2072 for ResNets).
A user's own ``nn.Module`` plugs in through ``EncoderFeatures(module, preprocess=...)``.
Frames of all parallel envs are encoded in one batch; EMA-BN (momentum > 0) updates on
those batches and is paused for evaluation and for demo features.
"""

from __future__ import annotations

import hashlib
import json
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

Obs = dict[str, np.ndarray] | np.ndarray


class FeatureExtractor(ABC):
    """Maps a batch of observations to float32 policy inputs (N, dim)."""

    dim: int
    name: str

    @abstractmethod
    def __call__(self, obs: Obs) -> np.ndarray: ...

    def identity(self) -> dict[str, Any]:
        """Everything that changes the features (for cache keys and run configs)."""
        return {"name": self.name, "dim": self.dim}

    def paused(self):
        """Context in which extraction leaves any adaptive state (EMA-BN) untouched."""
        return nullcontext()

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Adaptive state to checkpoint (EMA-BN statistics); empty when there is none."""
        return {}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        if state:
            raise ValueError(f"{self.name} has no state to load, got {list(state)[:4]}")


class StateFeatures(FeatureExtractor):
    """The environment's state vector (39 / 46 / 45 / 39 for door / hammer / pen / relocate)."""

    def __init__(self, state_dim: int) -> None:
        self.dim, self.name = state_dim, "state"

    def __call__(self, obs: Obs) -> np.ndarray:
        x = obs["state"] if isinstance(obs, dict) else obs
        x = np.asarray(x, dtype=np.float32)
        return x[None] if x.ndim == 1 else x


class EncoderFeatures(FeatureExtractor):
    """Encoder features of ``obs["pixels"]`` concatenated with ``obs["proprio"]``.

    ``encoder`` is an ``hindex_repr.Encoder`` (its own preprocessing is used) or any
    ``nn.Module`` with a ``preprocess`` callable (uint8 NHWC numpy -> model input tensor).
    ``dtype=torch.bfloat16`` casts the encoder for speed (an option, never a default;
    features drift slightly from fp32). Features are always returned as float32.
    """

    def __init__(
        self,
        encoder: nn.Module,
        *,
        preprocess: Callable[[np.ndarray], torch.Tensor] | None = None,
        momentum: float = 0.0,
        proprio_dim: int = 24,
        dtype: torch.dtype = torch.float32,
        batch_size: int = 64,
        channels_last: bool = True,
    ) -> None:
        from hindex_repr import Encoder
        from hindex_repr.adapters import convert_to_ema_bn, ema_bn_layers

        self.encoder = encoder.eval()
        self.encoder.requires_grad_(False)
        if preprocess is None:
            if not isinstance(encoder, Encoder):
                raise ValueError("a plain nn.Module encoder needs preprocess=... (frames -> tensor)")
            preprocess = encoder.preprocess
        self.preprocess = preprocess
        self.momentum = float(momentum)
        if self.momentum > 0:
            convert_to_ema_bn(self.encoder, self.momentum)
        self._ema = ema_bn_layers(self.encoder)
        self.dtype, self.batch_size = dtype, batch_size
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.encoder.to(dtype=dtype, memory_format=self.memory_format)
        self.device = next(self.encoder.parameters()).device
        self.proprio_dim = proprio_dim
        self.feature_dim = int(getattr(encoder, "feature_dim", 0)) or self._probe_dim()
        self.dim = self.feature_dim + proprio_dim
        self.name = f"encoder:{getattr(encoder, 'name', type(encoder).__name__)}"

    def _probe_dim(self) -> int:
        with torch.inference_mode():
            x = self.preprocess(np.zeros((1, 224, 224, 3), np.uint8)).to(self.device, self.dtype)
            return int(self.encoder(x).reshape(1, -1).shape[1])

    def encode_frames(self, frames: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) uint8 -> (N, feature_dim) float32, in chunks of ``batch_size``."""
        out = []
        with torch.inference_mode():
            for i in range(0, len(frames), self.batch_size):
                x = (
                    self.preprocess(frames[i : i + self.batch_size])
                    .to(self.device, self.dtype)
                    .contiguous(memory_format=self.memory_format)
                )
                out.append(self.encoder(x).float().reshape(len(x), -1).cpu().numpy())
        return np.concatenate(out)

    def __call__(self, obs: Obs) -> np.ndarray:
        if not isinstance(obs, dict) or "pixels" not in obs:
            raise ValueError("encoder features need pixel observations: make the env with obs='pixels'")
        pixels, proprio = np.asarray(obs["pixels"]), np.asarray(obs["proprio"], np.float32)
        if pixels.ndim == 3:
            pixels, proprio = pixels[None], proprio[None]
        return np.concatenate([self.encode_frames(pixels), proprio], axis=1)

    def paused(self):
        from hindex_repr.adapters import ema_bn_paused

        return ema_bn_paused(self.encoder)

    def identity(self) -> dict[str, Any]:
        enc = self.encoder
        return {
            "name": self.name,
            "dim": self.dim,
            "weights_sha256": getattr(enc, "weights_sha256", None),
            "pretrained": getattr(enc, "pretrained", None),
            "adapter_sha256": getattr(enc, "adapter_sha256", None),
            "momentum": self.momentum,
            "dtype": str(self.dtype).replace("torch.", ""),
        }

    def state_dict(self) -> dict[str, torch.Tensor]:
        out = {}
        for i, m in enumerate(self._ema):
            out[f"ema.{i}.running_mean"] = m.running_mean.detach().float().cpu().clone()
            out[f"ema.{i}.running_var"] = m.running_var.detach().float().cpu().clone()
        return out

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        if len(state) != 2 * len(self._ema):
            raise ValueError(f"EMA-BN state has {len(state) // 2} layers, this encoder {len(self._ema)}")
        with torch.no_grad():
            for i, m in enumerate(self._ema):
                m.running_mean.copy_(state[f"ema.{i}.running_mean"])
                m.running_var.copy_(state[f"ema.{i}.running_var"])


def make_features(
    spec: str,
    *,
    state_dim: int,
    weights: str | None = "official",
    adapter: str | None = None,
    momentum: float = 0.0,
    device: str | None = None,
    dtype: torch.dtype = torch.float32,
    task: str | None = None,
) -> FeatureExtractor:
    """``"state"`` or ``"encoder:<name>"`` (any name of ``hindex_repr.list_encoders()``)."""
    if spec == "state":
        return StateFeatures(state_dim)
    if not spec.startswith("encoder:"):
        raise ValueError(f"observation spec must be 'state' or 'encoder:<name>', not {spec!r}")
    from hindex_repr import load_encoder

    name = spec.split(":", 1)[1]
    kwargs: dict[str, Any] = {"device": device}
    if adapter:
        kwargs["adapter"] = adapter
    elif name == "hindex" and weights == "official" and task:
        kwargs["task"] = task
    enc = load_encoder(name, weights=weights, **kwargs)
    return EncoderFeatures(enc, momentum=momentum, dtype=dtype)


def cached_features(
    extractor: FeatureExtractor,
    key: dict[str, Any],
    cache_dir: Path,
    produce: Callable[[], tuple[Sequence[np.ndarray], Sequence[np.ndarray], Sequence[np.ndarray]]],
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Demo (features, actions) per episode, computed once per key, cached as safetensors + JSON.

    ``produce()`` renders the episodes only on a cache miss and returns (frames, proprio,
    actions) per episode. ``key`` must hold every input that changes the result besides the
    extractor's identity (task, demo file checksum, camera, render size and quality...).
    """
    from hindex_repr.serialization import atomic_write_json, read_safetensors, save_safetensors_atomic

    full = {"extractor": extractor.identity(), **key}
    digest = hashlib.sha256(json.dumps(full, sort_keys=True, default=str).encode()).hexdigest()[:20]
    path = cache_dir / f"{digest}.safetensors"
    if path.is_file():
        tensors, _ = read_safetensors(path)
        n = len(tensors) // 2
        return [tensors[f"feat{i}"].numpy() for i in range(n)], [tensors[f"act{i}"].numpy() for i in range(n)]
    frames, proprio, actions = produce()
    with extractor.paused():
        feats = [extractor({"pixels": f, "proprio": p}) for f, p in zip(frames, proprio, strict=True)]
    acts = [np.asarray(a, np.float32) for a in actions]
    tensors = {f"feat{i}": torch.from_numpy(f) for i, f in enumerate(feats)}
    tensors |= {f"act{i}": torch.from_numpy(a) for i, a in enumerate(acts)}
    save_safetensors_atomic(path, tensors, {"key": json.dumps(full, sort_keys=True, default=str)})
    atomic_write_json(path.with_suffix(".json"), full)
    return feats, acts
