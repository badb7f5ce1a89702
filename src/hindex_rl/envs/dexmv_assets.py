"""Where the DexMV assets are, and the compiled scene of a task (with an arena's textures).

The asset folder holds dexmv-sim's models migrated for MuJoCo 4 (``adroit/``, ``arenas/``,
``objects/``, ``textures/``, ``experts/``; ``hindex_rl.envs.dexmv_fetch`` makes one from the
upstream archive); scenes are built from them (``hindex_rl.envs.dexmv_scenes``). It is looked
up in ``assets_dir=``, ``$HINDEX_DEXMV_ASSETS``, ``$HINDEX_DATA_DIR/dexmv`` and
``$HINDEX_HOME/dexmv``, in that order.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

from hindex_repr.errors import ConfigError, DataError
from hindex_repr.io import hindex_home

DEXMV_SIM = "https://github.com/yzqin/dexmv-sim"
DEXMV_SIM_COMMIT = "d857c16e4d6888a60560b12f5eca20c36e4073f6"
ARENAS = 10
"""H-InDex's extra table arenas, ``arenas/table_arena_1..10.xml`` (0 is the original)."""


class DexMVAssetsNotFoundError(DataError):
    """No DexMV asset folder holds the scene a task needs."""


def asset_roots(assets_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """The folders searched for DexMV assets, first match wins."""

    roots = [Path(assets_dir)] if assets_dir else []
    if os.environ.get("HINDEX_DEXMV_ASSETS", "").strip():
        roots.append(Path(os.environ["HINDEX_DEXMV_ASSETS"]))
    if os.environ.get("HINDEX_DATA_DIR"):
        roots.append(Path(os.environ["HINDEX_DATA_DIR"]) / "dexmv")
    roots.append(hindex_home() / "dexmv")
    return roots


def _has_components(root: Path) -> bool:
    return all((root / d).is_dir() for d in ("adroit", "arenas", "objects"))


def find_assets(assets_dir: str | os.PathLike[str] | None = None) -> Path:
    """The first asset folder holding the components (``adroit/``, ``arenas/``, ``objects/``)."""
    roots = asset_roots(assets_dir)
    for root in roots:
        if _has_components(root):
            _warn_if_fallback(root)
            return root
    raise DexMVAssetsNotFoundError(
        f"no DexMV assets in {[str(r) for r in roots]}; the DexMV tasks need dexmv-sim's models migrated to "
        f"MuJoCo 4 (adroit/, arenas/, objects/, textures/, experts/, from {DEXMV_SIM} @ {DEXMV_SIM_COMMIT[:7]}): "
        "run `hindex-rl assets dexmv` to fetch and migrate them into $HINDEX_HOME/dexmv, or pass assets_dir=... / "
        "set HINDEX_DEXMV_ASSETS to such a folder"
    )


_WARNED: set[str] = set()


def _warn_if_fallback(chosen: Path) -> None:
    """One warning when ``$HINDEX_DEXMV_ASSETS`` is set (or set empty) but another folder is used."""
    import warnings

    env = os.environ.get("HINDEX_DEXMV_ASSETS")
    if env is None or (env.strip() and Path(env) == chosen) or env in _WARNED:
        return
    _WARNED.add(env)
    why = "is empty" if not env.strip() else f"({env}) holds no adroit/, arenas/, objects/"
    warnings.warn(f"HINDEX_DEXMV_ASSETS {why}; using the DexMV assets in {chosen}", stacklevel=3)


def assets_record(assets_dir: str | os.PathLike[str] | None = None) -> dict[str, str | None]:
    """The asset folder in use and the sha256 of its ``MANIFEST.json`` (None where it has none),
    for run configs: two runs on different asset folders are told apart."""
    import hashlib

    root = find_assets(assets_dir)
    manifest = root / "MANIFEST.json"
    digest = hashlib.sha256(manifest.read_bytes()).hexdigest() if manifest.is_file() else None
    return {"dir": str(root.resolve()), "manifest_sha256": digest}


def scene_model(
    scene: str, assets_dir: str | os.PathLike[str] | None = None, *, arena: int = 0, geometry=None
) -> mujoco.MjModel:
    """The compiled scene, built from the components (``hindex_rl.envs.dexmv_scenes``); ``arena``
    k in 1..10 uses ``arenas/table_arena_k.xml`` (H-InDex's ``arena_id``: the table's textures);
    ``geometry`` (a ``tasks.dexmv.SceneGeometry``) sets the tank height and mug scale."""
    if not isinstance(arena, int) or not 0 <= arena <= ARENAS:
        raise ConfigError(f"arena must be an integer 0..{ARENAS} (0: the original table), got {arena!r}")
    from .dexmv_scenes import build_scene

    return build_scene(scene, find_assets(assets_dir), arena=arena, geometry=geometry)
