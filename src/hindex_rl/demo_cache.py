"""Which trials share a demo-feature cache entry, and whether one is on disk already.

A pixel trial renders and encodes its demos once; the features are cached under
``$HINDEX_HOME/features`` keyed by everything that changes them, the encoder's weights included
(``features.cached_features``). That key is known only once the encoder is loaded, so each entry
is also named by the config fields it depends on (``demo_cache_key``): the cost estimate can then
tell, before anything is loaded, that a trial will read its demos from the cache.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from hindex_repr.io import hindex_home

from .config import TrainConfig

UNCACHED = "uncached"
"""In a ``demo_cache_key``: the trial never reads the cache (each converts its own demos)."""
BY_CONFIG = "by-config"
"""The folder (inside the feature cache) naming each entry by its config fields."""


def release_ema(cfg: TrainConfig) -> bool:
    """Whether ``cfg``'s trial keeps the release's EMA-BN timing: an encoder whose statistics move
    (momentum > 0) under ``ema_updates='release'``."""
    return cfg.ema.ema_updates == "release" and (cfg.ema.momentum or 0) > 0 and cfg.obs != "state"


def demo_cache_key(cfg: TrainConfig) -> tuple:
    """What a pixel trial's demo-feature cache entry depends on (``features.cached_features``):
    trials sharing it render and encode the demos once, the later ones read the cache."""
    d = cfg.to_json()
    keys = ("task", "obs", "weights", "adapter", "demos", "num_demos", "demo_steps", "cameras", "size",
            "render_quality", "demo_construction", "dexmv_scenes", "precision", "bf16", "encoder_backend", "momentum",
            "ema_scope")  # fmt: skip
    seed = cfg.seed if cfg.demo.demo_construction == "release" else None
    if release_ema(cfg):
        # the release's EMA timing converts the demos step by step into the statistics every trial:
        # never read from the cache, so every trial pays for its own demo pass
        return (*(str(d.get(k)) for k in keys), UNCACHED, cfg.seed)
    return (*(str(d.get(k)) for k in keys), seed)


def demo_cache_alias(cfg: TrainConfig) -> str | None:
    """The name ``cfg``'s demo-feature cache entry is recorded under (``BY_CONFIG``), or None where
    its trial never reads the cache (state runs; the release's EMA timing)."""
    key = demo_cache_key(cfg)
    if cfg.obs == "state" or UNCACHED in key:
        return None
    from .envs.gl import backend_in_use

    # the simulator, its looks and the GL backend change the frames too (--sim warp, --visuals); a
    # weights, adapter or demo file rewritten at the same path changes the entry (its size and time)
    d = cfg.to_json()
    stamps = {k: _stamp(d.get(k)) for k in ("weights", "adapter", "demos")}
    named = [*key, cfg.sim_kwargs(), cfg.render_kwargs(), backend_in_use(), stamps]
    return hashlib.sha256(json.dumps(named, sort_keys=True, default=str).encode()).hexdigest()[:20]


def _stamp(value: object) -> list[int] | None:
    """(size, modification time in ns) of ``value`` where it names a file, else None."""
    if not isinstance(value, str) or not value:
        return None
    path = Path(value).expanduser()
    try:
        st = path.stat() if path.is_file() else None
    except OSError:
        return None
    return None if st is None else [st.st_size, st.st_mtime_ns]


def demo_features_cached(cfg: TrainConfig, cache_dir: Path | None = None) -> bool:
    """Whether a trial of ``cfg`` (resolved) will find its demo features on disk: an earlier run
    wrote the entry its config names, and the entry is still there."""
    from hindex_repr.errors import HindexError
    from hindex_repr.io import read_json

    alias = demo_cache_alias(cfg)
    if alias is None:
        return False
    folder = cache_dir or hindex_home() / "features"
    record = folder / BY_CONFIG / f"{alias}.json"
    try:
        entry = read_json(record, what="demo-feature cache record").get("entry")
    except (HindexError, OSError, ValueError, AttributeError):  # absent or unreadable: not known to be cached
        return False
    return isinstance(entry, str) and (folder / entry).is_file()
