"""From environment observations to policy inputs: one ``nn.Module`` per observation key.

In the manner of stable-baselines3's ``CombinedExtractor``: ``CombinedFeatures`` holds one
extractor per observation key and concatenates their outputs in a fixed order:

1. ``pixels`` (``EncoderFeatures``): the encoder's features of every camera, in the task's
   camera order (``pixels``, then ``pixels/<camera>`` for the others), all cameras and all
   parallel envs encoded in one batch;
2. ``proprio`` (``ProprioFeatures``): the hand's joint positions (24-d for Adroit);
3. ``state`` (``StateFeatures``): the simulator's state vector (privileged; ``obs="state"``).

So a ResNet encoder on one camera gives 2048 + 24 = 2072 inputs, on three cameras
3 x 2048 + 24 = 6168. A user's own ``nn.Module`` plugs in as
``EncoderFeatures(module, preprocess=...)``. EMA BatchNorm (``load_encoder(momentum=m)``, m > 0)
lives inside the encoder, updates on the batches it encodes, and is paused by ``paused()``
(evaluation, demo features); its statistics are saved by layer name (``adaptive_state_dict``).
``ema_streams(n)`` / ``route(stream, rank)`` time its updates as the released code did: per
observation row (one world's step, or one demo step), all of the row's camera frames one update
batch, in that row's statistics stream (``hindex_repr.adapters.ema_bn_streams``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hindex_repr.adapters import EmaBatchNorm2d, EmaStreams, ema_bn_paused, ema_bn_settings, ema_bn_streams
from hindex_repr.encoder import Encoder
from hindex_repr.errors import ConfigError, DataError, HindexError
from hindex_repr.io import atomic_write_json
from hindex_repr.load import load_encoder
from hindex_repr.tensors import read_safetensors, save_safetensors_atomic, tensors_digest

from .config import obs_encoder

Obs = Mapping[str, np.ndarray] | np.ndarray

KEY_ORDER = ("pixels", "proprio", "state")
"""The order ``CombinedFeatures`` concatenates its extractors in."""


class FeaturesExtractor(nn.Module):
    """One observation key's array (batched, numpy) -> float32 features (N, features_dim)."""

    features_dim: int

    def fingerprint(self) -> dict[str, Any]:
        """Everything that changes this extractor's output (cache keys, run configs)."""
        return {"type": type(self).__name__, "features_dim": self.features_dim}


class StateFeatures(FeaturesExtractor):
    """The simulator's state vector, as float32 (39 / 46 / 45 / 39 for door / hammer / pen / relocate)."""

    def __init__(self, state_dim: int) -> None:
        super().__init__()
        self.features_dim = int(state_dim)

    def forward(self, x: np.ndarray) -> torch.Tensor:
        x = np.asarray(x, dtype=np.float32)
        x = x[None] if x.ndim == 1 else x
        if x.shape[-1] != self.features_dim:
            raise DataError(f"state observations have {x.shape[-1]} values, expected {self.features_dim}")
        return torch.from_numpy(np.ascontiguousarray(x))


class ProprioFeatures(StateFeatures):
    """The robot's proprioception (hand joint positions), as float32."""


class EncoderFeatures(FeaturesExtractor):
    """Encoder features of one or more camera frames, concatenated in camera order.

    ``encoder`` is a ready encoder, as stable-baselines3's extractors receive theirs: an
    ``hindex_repr.Encoder`` from ``load_encoder(name, ..., momentum=, ema_scope=, backend=,
    precision=)`` (its own preprocessing is used), or any ``nn.Module`` with a ``preprocess``
    callable (uint8 NHWC numpy -> model input tensor), converted to EMA-BN or cast by its owner
    (``convert_to_ema_bn``, ``.to(torch.bfloat16)``). This extractor only maps observations to
    tensors: its EMA-BN momentum, precision and backend are the encoder's, read here for the
    fingerprint. ``keys`` are the observation keys of the cameras (``("pixels",)`` for one
    camera). Features are always returned as float32.
    """

    def __init__(
        self,
        encoder: nn.Module,
        *,
        keys: Sequence[str] = ("pixels",),
        preprocess: Callable[[np.ndarray], torch.Tensor] | None = None,
        batch_size: int | None = None,
        channels_last: bool = True,
        **settings: Any,
    ) -> None:
        super().__init__()

        unknown = set(settings) - {"momentum", "ema_scope", "dtype", "backend"}
        if unknown:
            raise TypeError(f"EncoderFeatures got unexpected keyword arguments {sorted(unknown)}")
        if settings:  # what earlier versions took here: the encoder's settings now
            raise ConfigError(
                f"EncoderFeatures takes a ready encoder, not {', '.join(sorted(settings))}=: pass momentum, "
                "ema_scope, backend and precision to load_encoder(...) (or convert_to_ema_bn / .to(dtype) on "
                "your own module) and give EncoderFeatures the result"
            )
        if not keys:
            raise ConfigError("EncoderFeatures needs at least one camera key")
        self.encoder = encoder.eval()
        self.encoder.requires_grad_(False)
        if preprocess is None:
            if not isinstance(encoder, Encoder):
                raise ConfigError("a plain nn.Module encoder needs preprocess=... (uint8 frames -> tensor)")
            preprocess = encoder.preprocess
        self.preprocess = preprocess
        self.keys = tuple(keys)
        ema = ema_bn_settings(encoder)
        self.momentum, self.ema_scope = float(ema["momentum"]), ema["scope"]
        self.device = next(self.encoder.parameters()).device
        # frames per encoder call: 64 on a CPU (cache-sized), 1024 on a GPU (batched worlds' frames)
        self.batch_size = int(batch_size or (64 if self.device.type == "cpu" else 1024))
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format
        self.backend = encoder.backend_info() if isinstance(encoder, Encoder) else {"backend": "torch"}
        # a compiled backend takes fp32 input and runs at its own precision; torch runs in the weights' dtype
        self.dtype = next(encoder.parameters()).dtype if self.backend["backend"] == "torch" else torch.float32
        self.encoder.to(memory_format=self.memory_format)
        self.device = next(self.encoder.parameters()).device
        self.frame_dim = int(getattr(encoder, "feature_dim", 0)) or self._probe_dim()
        self.features_dim = self.frame_dim * len(self.keys)
        self.name = getattr(encoder, "name", type(encoder).__name__)
        self._streams: EmaStreams | None = None
        self._rows: tuple[np.ndarray, np.ndarray] | None = None
        # weights from no file (random init, a user's module) are identified by their bytes
        self.weights_digest = None
        if getattr(encoder, "weights_sha256", None) is None:
            self.weights_digest = tensors_digest(
                {k: v for k, v in self.encoder.state_dict().items() if "running_" not in k and "num_batches" not in k}
            )

    def _probe_dim(self) -> int:
        """The feature width, from one frame of zeros (EMA-BN paused: probing must not move statistics)."""
        with torch.inference_mode(), ema_bn_paused(self.encoder):
            x = self.preprocess(np.zeros((1, 224, 224, 3), np.uint8)).to(self.device, self.dtype)
            return int(self.encoder(x).reshape(1, -1).shape[1])

    def encode_frames(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(N, H, W, 3) uint8 (numpy, or a tensor on any device) -> (N, frame_dim) float32 on the CPU,
        in chunks of ``batch_size``."""
        out = []
        with torch.inference_mode():
            for i in range(0, len(frames), self.batch_size):
                x = (
                    self.preprocess(frames[i : i + self.batch_size])
                    .to(self.device, self.dtype)
                    .contiguous(memory_format=self.memory_format)
                )
                out.append(self.encoder(x).float().reshape(len(x), -1).cpu())
        return torch.cat(out)

    def forward(self, obs: Mapping[str, np.ndarray]) -> torch.Tensor:
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise DataError(
                f"observations have no {missing} frames (keys {sorted(obs)}); make the env with obs='pixels' "
                f"and cameras for {list(self.keys)}"
            )
        # frames on a device (MuJoCo Warp's renderer) stay torch tensors there: no host copy
        views = [obs[k] if isinstance(obs[k], torch.Tensor) else np.asarray(obs[k]) for k in self.keys]
        views = [v[None] if v.ndim == 3 else v for v in views]
        n = len(views[0])
        if self._streams is not None:  # row-major frames, stacked there: no camera-major copy first
            return self._encode_routed(views, n)
        if len(views) == 1:
            frames = views[0]
        elif isinstance(views[0], torch.Tensor):
            frames = torch.cat(views)
        else:
            frames = np.concatenate(views)
        feats = self.encode_frames(frames)  # one batch
        return feats.reshape(len(views), n, self.frame_dim).permute(1, 0, 2).reshape(n, self.features_dim)

    def _encode_routed(self, views: list, n: int) -> torch.Tensor:
        """``forward`` inside ``ema_streams``: frames row-major (row i's cameras together), each
        row one update batch of its stream, chunks cut at row boundaries."""
        assert self._streams is not None
        if self._rows is None or len(self._rows[0]) != n:
            got = None if self._rows is None else len(self._rows[0])
            raise DataError(f"EMA-BN streams are open: route(stream, rank) must name each of the {n} rows (got {got})")
        stream, rank = self._rows
        cams = len(views)
        stack = torch.stack if isinstance(views[0], torch.Tensor) else np.stack
        frames = stack(views, 1).reshape(n * cams, *views[0].shape[1:])
        per = max(1, self.batch_size // cams)
        out = []
        with torch.inference_mode():
            for lo in range(0, n, per):
                hi = min(n, lo + per)
                self._streams.plan(np.repeat(stream[lo:hi], cams), np.repeat(rank[lo:hi], cams))
                x = (
                    self.preprocess(frames[lo * cams : hi * cams])
                    .to(self.device, self.dtype)
                    .contiguous(memory_format=self.memory_format)
                )
                out.append(self.encoder(x).float().reshape(hi - lo, -1).cpu())
        return torch.cat(out)

    @contextmanager
    def ema_streams(self, streams: int, *, keep: bool = False) -> Iterator[None]:
        """Within the block, encoding routes each observation row (``route``) to one of
        ``streams`` copies of the EMA-BN statistics; ``keep=True`` (one stream) writes it back."""
        with ema_bn_streams(self.encoder, streams, keep=keep) as handle:
            self._streams, self._rows = handle, None
            try:
                yield
            finally:
                self._streams, self._rows = None, None

    def route(self, stream: Sequence[int] | np.ndarray, rank: Sequence[int] | np.ndarray | None = None) -> None:
        """The next encodings' rows: row i updates stream ``stream[i]`` (-1: none) at turn ``rank[i]``."""
        s = np.asarray(stream, np.int64).reshape(-1)
        self._rows = (s, np.zeros_like(s) if rank is None else np.asarray(rank, np.int64).reshape(-1))

    def paused(self):
        """Context in which encoding leaves the EMA-BN statistics untouched."""

        return ema_bn_paused(self.encoder)

    def ema_layers(self) -> list[tuple[str, nn.Module]]:
        """(name, layer) of every EMA-BN layer in the encoder, by module name."""

        return [(n, m) for n, m in self.encoder.named_modules() if isinstance(m, EmaBatchNorm2d)]

    def fingerprint(self) -> dict[str, Any]:
        enc = self.encoder
        return {
            "type": type(self).__name__,
            "encoder": self.name,
            "features_dim": self.features_dim,
            "cameras": list(self.keys),
            "weights_sha256": getattr(enc, "weights_sha256", None),
            "weights_digest": self.weights_digest,
            "pretrained": getattr(enc, "pretrained", None),
            "pretraining_declared": getattr(enc, "pretrained_known", True),
            "adapter_sha256": getattr(enc, "adapter_sha256", None),
            "momentum": self.momentum,
            "ema_scope": self.ema_scope,
            "ema_bn_layers": len(self.ema_layers()),
            "dtype": str(self.dtype).replace("torch.", ""),
            "backend": {k: v for k, v in self.backend.items() if k in ("backend", "precision", "reason")},
            # a --weights FILE's digest and whether it is the official checkpoint (absent otherwise, so
            # the fingerprints, and the feature-cache keys made from them, of other runs are unchanged)
            **({"weights_file": enc.weights_file} if getattr(enc, "weights_file", None) else {}),
        }


class CombinedFeatures(nn.Module):
    """Concatenation of one extractor per observation key, in ``KEY_ORDER``.

    ``forward`` takes a dict of batched (or single) observations, or the bare state vector
    when ``state`` is the only key, and returns float32 (N, features_dim) on the CPU.
    """

    def __init__(self, extractors: Mapping[str, FeaturesExtractor]) -> None:
        super().__init__()
        unknown = set(extractors) - set(KEY_ORDER)
        if unknown or not extractors:
            raise ConfigError(f"extractor keys must be among {KEY_ORDER}, got {sorted(extractors)}")
        self.extractors = nn.ModuleDict({k: extractors[k] for k in KEY_ORDER if k in extractors})
        self.features_dim = sum(e.features_dim for e in self.extractors.values())

    @property
    def obs_mode(self) -> str:
        """What the env must produce: ``"state"`` (the vector alone) or ``"pixels"`` (the dict)."""
        return "state" if list(self.extractors) == ["state"] else "pixels"

    @property
    def pixels(self) -> EncoderFeatures | None:
        return self.extractors["pixels"] if "pixels" in self.extractors else None  # noqa: SIM401

    @property
    def name(self) -> str:
        return "state" if self.pixels is None else f"encoder:{self.pixels.name}"

    def forward(self, obs: Obs) -> torch.Tensor:
        if not isinstance(obs, Mapping):
            if self.obs_mode != "state":
                raise DataError("encoder features need pixel observations: make the env with obs='pixels'")
            obs = {"state": obs}
        parts = []
        for key, ext in self.extractors.items():
            if key == "pixels":
                parts.append(ext(obs))
            elif key not in obs:
                raise DataError(f"observations have no {key!r} (keys {sorted(obs)})")
            else:
                parts.append(ext(obs[key]))
        return torch.cat(parts, dim=1) if len(parts) > 1 else parts[0]

    def extract(self, obs: Obs) -> np.ndarray:
        """``forward`` as a float32 numpy array."""
        return self(obs).numpy()

    @contextmanager
    def paused(self) -> Iterator[None]:
        """Context in which extraction leaves any adaptive state (EMA-BN) untouched."""
        with self.pixels.paused() if self.pixels is not None else nullcontext():
            yield

    @property
    def adaptive(self) -> bool:
        """Whether extraction changes state as it runs (EMA-BN layers with momentum > 0)."""
        return self.pixels is not None and any(m.ema_momentum > 0 for _, m in self.pixels.ema_layers())

    @contextmanager
    def ema_streams(self, streams: int, *, keep: bool = False) -> Iterator[None]:
        """``EncoderFeatures.ema_streams`` on the pixel extractor (nothing to route without EMA-BN)."""
        with self.pixels.ema_streams(streams, keep=keep) if self.adaptive else nullcontext():
            yield

    def route(self, stream: Sequence[int] | np.ndarray, rank: Sequence[int] | np.ndarray | None = None) -> None:
        """``EncoderFeatures.route``: the statistics stream (and turn) of each observation row (read
        only inside ``ema_streams``; a per-step call, so it walks no modules)."""
        if self.pixels is not None:
            self.pixels.route(stream, rank)

    def fingerprint(self) -> dict[str, Any]:
        """Everything that changes the features (cache keys and run configs)."""
        return {
            "name": self.name,
            "features_dim": self.features_dim,
            "order": list(self.extractors),
            "extractors": {k: e.fingerprint() for k, e in self.extractors.items()},
        }

    def adaptive_state_dict(self) -> dict[str, torch.Tensor]:
        """EMA-BN statistics by layer name (``pixels.<layer>.running_mean``); empty without EMA-BN."""
        out: dict[str, torch.Tensor] = {}
        if self.pixels is not None:
            for name, m in self.pixels.ema_layers():
                out[f"pixels.{name}.running_mean"] = m.running_mean.detach().float().cpu().clone()
                out[f"pixels.{name}.running_var"] = m.running_var.detach().float().cpu().clone()
        return out

    def load_adaptive_state_dict(self, state: Mapping[str, torch.Tensor]) -> None:
        """Restore what ``adaptive_state_dict`` returned; any name mismatch is an error."""
        have = set(self.adaptive_state_dict())
        if set(state) != have:
            raise DataError(
                f"EMA-BN state does not match this encoder: missing {sorted(have - set(state))[:4]}, "
                f"unexpected {sorted(set(state) - have)[:4]}"
            )
        if self.pixels is None:
            return
        with torch.no_grad():
            for name, m in self.pixels.ema_layers():
                m.running_mean.copy_(state[f"pixels.{name}.running_mean"])
                m.running_var.copy_(state[f"pixels.{name}.running_var"])


def make_features(
    obs: str,
    task: Any,
    *,
    cameras: Sequence[str] = (),
    weights: str | None = "official",
    adapter: str | None = None,
    momentum: float = 0.0,
    ema_scope: str = "all",
    device: str | None = None,
    precision: str = "fp32",
    backend: str = "torch",
    proprio: str = "hand",
) -> CombinedFeatures:
    """``"state"`` or ``"encoder:<name>"`` (any of ``hindex_repr.list_encoders()``) for ``task``.

    ``proprio``: which proprioception goes beside the encoder features (``TaskSpec.proprio_width``).

    ``cameras`` default to the task's paper cameras; with several, one encoder sees all. The
    encoder settings go to ``load_encoder`` unchanged (``precision``: ``fp32``, ``bf16`` or
    ``auto``, one meaning for every backend); the extractor receives the ready encoder.
    """

    from .tasks.spec import camera_key, get_task

    spec = get_task(task)
    if obs == "state":
        return CombinedFeatures({"state": StateFeatures(spec.state_dim)})
    if not obs.startswith("encoder:"):
        raise ConfigError(f"obs={obs!r}: use 'state' or 'encoder:<name>'")
    enc = load_encoder(
        obs_encoder(obs),
        weights=weights,
        adapter=adapter or None,
        task=spec.name,  # every encoder gets the task: one with per-task weights (hindex) picks them
        device=device,
        backend=backend,
        precision=precision,
        momentum=momentum,
        ema_scope=ema_scope,
    )
    if weights not in (None, "official", "random"):
        enc.weights_file = weights_file_record(obs_encoder(obs), weights)
    cams = tuple(cameras) or spec.cameras
    keys = [camera_key(i, c) for i, c in enumerate(cams)]
    width = spec.proprio_width(proprio)
    return CombinedFeatures({"pixels": EncoderFeatures(enc, keys=keys), "proprio": ProprioFeatures(width)})


class FrameHistory:
    """CortexBench's FLARE fusion of the last ``k`` frames' encoder features, proprio appended once.

    For a window ``e_1 .. e_k`` of pixel features (oldest first) the policy sees
    ``[e_2 - e_1, ..., e_k - e_(k-1), e_k]`` followed by the rest of the features (proprio), as
    eai-vc's ``fuse_embeddings_flare`` and ``FrozenEmbeddingWrapper`` build it; at an episode's
    first step the window holds k copies of its first frame. Stateless: the caller keeps one
    window per environment (``start`` / ``push``), so pipelined groups cannot mix windows.
    """

    def __init__(self, k: int, pixel_slice: slice, total_dim: int) -> None:
        if k < 1:
            raise ConfigError(f"frame_history={k}: must be >= 1")
        self.k, self.pix, self.total_dim = int(k), pixel_slice, int(total_dim)
        self.pixel_dim = pixel_slice.stop - pixel_slice.start
        self.out_dim = self.total_dim + (self.k - 1) * self.pixel_dim

    @classmethod
    def of(cls, features: CombinedFeatures, k: int) -> FrameHistory:
        """The history over ``features``' pixel part (k = 1 passes features through unchanged)."""
        if k > 1 and features.pixels is None:
            raise ConfigError(f"frame_history={k} fuses encoder features: pass --obs encoder:<name>")
        start = 0
        for key in features.extractors:
            dim = features.extractors[key].features_dim
            if key == "pixels":
                return cls(k, slice(start, start + dim), features.features_dim)
            start += dim
        return cls(1, slice(0, 0), features.features_dim)

    def start(self, feats: np.ndarray) -> np.ndarray:
        """Windows (n, k, pixel_dim) for episodes whose first features are ``feats`` (n, total)."""
        return np.repeat(feats[:, None, self.pix], self.k, axis=1)

    def push(self, window: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """The windows after the frames ``feats``: the oldest drops out."""
        return np.concatenate([window[:, 1:], feats[:, None, self.pix]], axis=1)

    def fuse(self, window: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """Policy inputs (n, out_dim) from the windows and the current features' non-pixel part."""
        if self.k == 1:
            return feats
        deltas = np.diff(window, axis=1).reshape(len(window), -1)
        rest = np.concatenate([feats[:, : self.pix.start], feats[:, self.pix.stop :]], axis=1)
        return np.concatenate([deltas, window[:, -1], rest], axis=1).astype(np.float32)

    def episode(self, feats: np.ndarray) -> np.ndarray:
        """Policy inputs for one whole episode's features (T, total) -> (T, out_dim): step t's window
        holds frames t-k+1 .. t, indices before the first frame clamped to it (its k copies)."""
        if self.k == 1 or len(feats) == 0:
            return feats
        idx = np.clip(np.arange(len(feats))[:, None] + np.arange(1 - self.k, 1)[None], 0, None)
        return self.fuse(feats[:, self.pix][idx], feats)


def registry_digests(encoder: str | None) -> tuple[tuple[str, ...], bool] | None:
    """The sha256 digests (full, or published prefixes) the registry holds for ``encoder``'s official
    checkpoints, and whether they cover every official source (so a digest outside them is, for
    certain, not an official file). None for a name outside the zoo (``timm:``, a factory)."""
    from hindex_repr.registry import get_entry

    if not encoder:
        return None
    try:
        cfg = get_entry(encoder).cfg
    except HindexError:  # timm or a factory: the registry knows no official file
        return None
    bases = [cfg]
    if cfg.adapter_base:  # an adapter's encoder runs on its base's weights (hindex: frankmocap_hand)
        with contextlib.suppress(HindexError):
            bases.append(get_entry(cfg.adapter_base).cfg)
    sources = [s for c in bases for s in c.sources]
    return tuple(s.sha256 for s in sources if s.sha256), bool(sources) and all(s.sha256 for s in sources)


def official_match(encoder: str | None, sha256: str | None) -> str | None:
    """The registry digest that ``sha256`` (a file's full digest) matches among ``encoder``'s official
    checkpoints, else None: the one test of "these are the official weights", re-run wherever a
    record is read, so no field of a record (``official``, ``pretrained``) is taken on trust."""
    from hindex_repr.io import digest_matches

    known = registry_digests(encoder)
    if not sha256 or known is None:
        return None
    return next((d for d in known[0] if digest_matches(str(sha256), d)), None)


def weights_file_record(encoder: str, path: str | os.PathLike[str]) -> dict[str, Any]:
    """What a run records of a ``--weights FILE``: its path, its sha256, and whether that digest is
    one of the registry's official checkpoints for ``encoder`` (``EncoderCfg.sources``' sha256, a
    full digest or the published prefix), with the digest it matched. Only such a file makes the
    run the encoder's official record; any other file is *user weights*. (``official`` is written
    for people reading the record: ``weights_label`` re-derives it from ``sha256``.)"""
    from hindex_repr.io import file_digest

    sha = file_digest(path)
    match = official_match(encoder, sha)
    return {"path": str(path), "sha256": sha, "official": match is not None, "official_sha256": match}


USER_WEIGHTS = "user weights"
"""The label of an encoder run from a ``--weights FILE`` that is not its official checkpoint."""


def weights_label(features: Mapping[str, Any], encoder: str | None = None) -> str:
    """What a run's encoder weights are, from its features fingerprint (``config.json``'s
    ``features``; the one record every label reads): 'none' (state), 'pretrained', 'RANDOM
    WEIGHTS', 'user weights' (a ``--weights FILE``, or recorded weights, whose sha256 is not the
    registry's official checkpoint's), or 'user encoder, pretraining not declared' (a factory
    without ``pretrained``).

    Derived from the recorded digests, never from the record's own claims: a ``weights_file`` is
    official only if its ``sha256`` matches the registry (whatever its ``official`` says); a zoo
    encoder is pretrained only if it recorded the digest of the weights it loaded (random weights
    have none) and, where the registry's digests cover every official source, that digest is one of
    them. An edited ``config.json`` cannot turn a random ResNet-50 into the official one.
    ``encoder``: the encoder the run's config names (default: the fingerprint's own name; a run
    record passes its config's, so a fingerprint stripped of its name is still checked)."""
    pix = (features.get("extractors") or {}).get("pixels")
    if not pix:
        return "none"
    encoder = encoder or pix.get("encoder")
    if isinstance(pix.get("weights_file"), Mapping):
        return "pretrained" if official_match(encoder, pix["weights_file"].get("sha256")) else USER_WEIGHTS
    if pix.get("pretraining_declared") is False or pix.get("pretrained") is None:
        return "user encoder, pretraining not declared"
    known = registry_digests(encoder)
    if known is None:  # outside the zoo: no digest to check the claim against
        return "pretrained" if pix["pretrained"] else "RANDOM WEIGHTS"
    sha = pix.get("weights_sha256")
    if not pix["pretrained"] or not sha:  # loaded weights always leave their digest: none means random
        return "RANDOM WEIGHTS"
    if known[1] and official_match(encoder, sha) is None:
        return USER_WEIGHTS
    return "pretrained"


def cache_entry_problem(feats: Sequence[np.ndarray], acts: Sequence[np.ndarray], lengths: Sequence[int] | None,
                        width: int) -> str | None:  # fmt: skip
    """What is wrong with a demo-feature cache entry read back (None when it can be used): the one
    check of an entry's episodes, rows, feature width (an entry of another encoder width) and values
    (NaN or infinite: a poisoned entry would otherwise surface much later as a failed NPG step)."""
    rows = [len(f) for f in feats]
    if rows != [len(a) for a in acts] or (lengths is not None and rows != list(lengths)):
        want = f"{len(lengths)} demos of {sum(lengths)} steps" if lengths is not None else "one row per action"
        return f"holds {len(feats)} episodes of {sum(rows)} rows, expected {want}"
    widths = sorted({f.shape[1] if f.ndim == 2 else -1 for f in feats})
    if widths and widths != [width]:
        return f"holds features {'/'.join(map(str, widths))} wide, expected {width} (this extractor's)"
    if len({a.shape[1:] for a in acts}) > 1:
        return "holds actions of several widths"
    bad = next((i for i, (f, a) in enumerate(zip(feats, acts, strict=True))
                if not (np.isfinite(f).all() and np.isfinite(a).all())), None)  # fmt: skip
    if bad is not None:
        return f"holds NaN or infinite values (episode {bad})"
    return None


def cached_features(
    extractor: CombinedFeatures,
    key: dict[str, Any],
    cache_dir: Path,
    produce: Callable[[], tuple[Sequence[Mapping[str, np.ndarray]], Sequence[np.ndarray]]],
    *,
    update_stats: bool = False,
    sequential: bool = True,
    on_episode: Callable[[int, int], None] | None = None,
    lengths: Sequence[int] | None = None,
    alias: str | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Demo (features, actions) per episode, computed once per key, cached as safetensors + JSON.

    ``produce()`` renders the episodes only on a cache miss and returns (observations,
    actions) per episode, observations as a dict of arrays over the episode's steps. ``key``
    must hold every input that changes the result besides the extractor's fingerprint (task,
    demo file checksum, cameras, render size and quality...).

    ``update_stats=True`` (the release's EMA timing) lets EMA-BN update while encoding the demos,
    as the released code converted them: frame by frame in demo order, each step's camera frames
    one update batch (batched exactly by ``ema_streams``), including each demo's last frame (the
    observation after its last action, which the release encodes and drops). Observations then
    hold one more step than the actions; the last row's features are dropped. The result depends
    on the statistics' history, so it is neither read from nor written to the cache.
    ``sequential=False`` keeps the library's earlier timing for runs recorded with it (one update
    per ``batch_size`` chunk, observations as long as the actions). ``on_episode(done, total)``
    after each episode is encoded. ``lengths``: the
    steps of each demo; an entry whose episodes or rows do not match them (a cache written by an
    interrupted or buggy run) is rebuilt with a warning, never used short. ``alias``: a name the
    entry is also recorded under once read or written (``demo_cache.BY_CONFIG``: its config fields,
    so the cost estimate knows it is cached before the encoder is loaded).
    """

    def encode(observations) -> list[np.ndarray]:
        out = []
        for o in observations:
            out.append(extractor.extract(o))
            if on_episode is not None:
                on_episode(len(out), len(observations))
        return out

    full = {"extractor": extractor.fingerprint(), **key}
    digest = hashlib.sha256(json.dumps(full, sort_keys=True, default=str).encode()).hexdigest()[:20]
    path = cache_dir / f"{digest}.safetensors"
    if update_stats and not sequential:
        observations, actions = produce()
        return encode(observations), [np.asarray(a, np.float32) for a in actions]
    if update_stats:
        observations, actions = produce()
        feats = []
        with extractor.ema_streams(1, keep=True):
            for i, (o, a) in enumerate(zip(observations, actions, strict=True)):
                counts = {k: len(v) for k, v in o.items()}
                rows = next(iter(counts.values()))
                if set(counts.values()) != {rows} or rows not in (len(a), len(a) + 1):
                    raise DataError(f"demo {i}: {len(a)} actions but observation rows {counts}; expected {len(a)} "
                                    f"or {len(a) + 1} rows (the frame after the last action) in every view alike: "
                                    "re-render the demos")  # fmt: skip
                extractor.route(np.zeros(rows, np.int64), np.arange(rows))  # one update per step, in order
                feats.append(extractor.extract(o)[: len(a)])
                if on_episode is not None:
                    on_episode(len(feats), len(observations))
        return feats, [np.asarray(a, np.float32) for a in actions]
    if path.is_file():
        import warnings

        try:
            tensors, _ = read_safetensors(path)
            n = len(tensors) // 2
            feats = [tensors[f"feat{i}"].numpy() for i in range(n)]
            acts = [tensors[f"act{i}"].numpy() for i in range(n)]
            problem = cache_entry_problem(feats, acts, lengths, extractor.features_dim)
            if problem:
                warnings.warn(f"demo-feature cache entry {path} {problem}; rebuilding it", stacklevel=2)
            else:
                _record_alias(cache_dir, alias, path)
                return feats, acts
        except (DataError, KeyError) as exc:
            warnings.warn(f"demo-feature cache entry {path} is corrupt ({exc}); rebuilding it", stacklevel=2)
    observations, actions = produce()
    with extractor.paused():
        feats = encode(observations)
    acts = [np.asarray(a, np.float32) for a in actions]
    tensors = {f"feat{i}": torch.from_numpy(f) for i, f in enumerate(feats)}
    tensors |= {f"act{i}": torch.from_numpy(a) for i, a in enumerate(acts)}
    save_safetensors_atomic(path, tensors, {"key": json.dumps(full, sort_keys=True, default=str)})
    atomic_write_json(path.with_suffix(".json"), full)
    _record_alias(cache_dir, alias, path)
    return feats, acts


def _record_alias(cache_dir: Path, alias: str | None, entry: Path) -> None:
    """Name ``entry`` by ``alias`` too (see ``cached_features``)."""
    if alias is not None:
        from .demo_cache import BY_CONFIG

        with contextlib.suppress(OSError):  # only the cost estimate reads it: a read-only shared cache still trains
            atomic_write_json(cache_dir / BY_CONFIG / f"{alias}.json", {"entry": entry.name})
