"""Where the DexMV assets are, and the compiled scene of a task (with an arena's textures).

The asset folder has dexmv-sim's layout as migrated for MuJoCo 4 (``adroit/``, ``arenas/``,
``objects/``, ``textures/``, ``experts/``) and the task scenes in ``scenes/``. It is looked
up in ``assets_dir=``, ``$HINDEX_DEXMV_ASSETS``, ``$HINDEX_DATA_DIR/dexmv`` and
``$HINDEX_HOME/dexmv``, in that order.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco

from hindex_repr.errors import ConfigError, DataError

DEXMV_SIM = "https://github.com/yzqin/dexmv-sim"
DEXMV_SIM_COMMIT = "d857c16e4d6888a60560b12f5eca20c36e4073f6"
ARENAS = 10
"""H-InDex's extra table arenas, ``arenas/table_arena_1..10.xml`` (0 is the original)."""


class DexMVAssetsNotFoundError(DataError):
    """No DexMV asset folder holds the scene a task needs."""


def asset_roots(assets_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """The folders searched for DexMV assets, first match wins."""
    from hindex_repr import hindex_home

    roots = [Path(assets_dir)] if assets_dir else []
    if os.environ.get("HINDEX_DEXMV_ASSETS"):
        roots.append(Path(os.environ["HINDEX_DEXMV_ASSETS"]))
    if os.environ.get("HINDEX_DATA_DIR"):
        roots.append(Path(os.environ["HINDEX_DATA_DIR"]) / "dexmv")
    roots.append(hindex_home() / "dexmv")
    return roots


def scene_path(scene: str, assets_dir: str | os.PathLike[str] | None = None) -> Path:
    """``scenes/<scene>.xml`` in the first asset folder holding it."""
    roots = asset_roots(assets_dir)
    for root in roots:
        p = root / "scenes" / f"{scene}.xml"
        if p.is_file():
            return p
    raise DexMVAssetsNotFoundError(
        f"DexMV scene {scene}.xml not found in {[str(r / 'scenes') for r in roots]}; the DexMV tasks need the "
        f"MuJoCo-4 asset folder (scenes/, adroit/, arenas/, objects/, textures/, experts/, from {DEXMV_SIM} "
        f"@ {DEXMV_SIM_COMMIT[:7]}): pass assets_dir=... or set HINDEX_DEXMV_ASSETS to it"
    )


def scene_model(scene: str, assets_dir: str | os.PathLike[str] | None = None, *, arena: int = 0) -> mujoco.MjModel:
    """The compiled scene; ``arena`` k in 1..10 swaps in ``arenas/table_arena_k.xml``'s textures,
    as H-InDex's ``arena_id`` does (the table and its legs change, geometry stays)."""
    if not isinstance(arena, int) or not 0 <= arena <= ARENAS:
        raise ConfigError(f"arena must be an integer 0..{ARENAS} (0: the original table), got {arena!r}")
    path = scene_path(scene, assets_dir)
    spec = mujoco.MjSpec.from_file(str(path))
    if arena:
        arena_xml = path.parent.parent / "arenas" / f"table_arena_{arena}.xml"
        if not arena_xml.is_file():
            raise DexMVAssetsNotFoundError(f"arena {arena} needs {arena_xml}, which is missing from the asset folder")
        for tex in ET.parse(arena_xml).getroot().iter("texture"):
            name, file = tex.get("name"), tex.get("file")
            if name and file:
                spec.texture(name).file = file  # both files sit one folder below the asset root
    try:
        return spec.compile()
    except ValueError as exc:
        raise DataError(f"DexMV scene {path} does not compile with mujoco {mujoco.__version__}: {exc}") from exc
