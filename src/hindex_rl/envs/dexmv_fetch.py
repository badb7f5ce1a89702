"""Make a MuJoCo-4 DexMV asset folder from the upstream dexmv-sim repository.

``fetch_dexmv_assets()`` downloads dexmv-sim at the pinned commit (GitHub's archive of
``yzqin/dexmv-sim``) and H-InDex's 10 extra table arenas and 9 textures, then
``migrate_dexmv_sim`` lays them out as ``hindex_rl.envs.dexmv_scenes`` reads them:

- ``adroit/`` and ``arenas/``: the XMLs with the MuJoCo-4 edits (asset README 1, 2, 7):
  ``apirate`` dropped; numeric attributes with commas read as MuJoCo 2's stream parser read
  them (``mujoco2_numbers``: the ``frontview`` quaternion); ``margin`` and ``gap`` given
  together become ``margin - gap`` and ``gap`` (MuJoCo 3.9's changelog migration);
- ``objects/<name>/``: each YCB object as dexmv-sim's ``YCBObject`` builds it at scale 1
  (sorted collision pieces, the visual mesh, its texture or, where the PNG is missing, a grey
  placeholder material: edit 5), and the mug in versions v0, v1, v2 and ``xml``;
- ``experts/<task>.npz``: the pickled mjrl experts read by ``hindex_rl.demos.mjrl_pickle``
  (no pickle code runs) and saved pickle-free.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from hindex_repr.downloads import download_url, host_reachable
from hindex_repr.errors import DataError, DownloadError
from hindex_repr.io import hindex_home, is_offline

from ..tasks.dexmv import EXPERTS, YCB, YCB_SIZE
from .dexmv_assets import DEXMV_SIM, DEXMV_SIM_COMMIT

HINDEX_COMMIT = "a0ccb9dbb8c63b7be306876ce6f9d84ae7962062"
ARCHIVE_URL = f"https://codeload.github.com/yzqin/dexmv-sim/zip/{DEXMV_SIM_COMMIT}"
HINDEX_ASSETS_URL = (
    f"https://raw.githubusercontent.com/YanjieZe/H-InDex/{HINDEX_COMMIT}/third_party/dexmv-sim/"
    "hand_imitation/env/models/assets"
)
HINDEX_EXTRA = [f"arenas/table_arena_{k}.xml" for k in range(1, 11)] + [
    f"textures/{t}.png" for t in ("floor1", "foil", "granite", "light_wood_v2", "metal", "purple", "silverRaw",
                                  "woodb", "woodr")
]  # fmt: skip
"""H-InDex's additions to dexmv-sim's assets (``arena_id`` 1..10)."""

YCB_ID = {name: obj.ycb_id for name, obj in YCB.items()}
"""The upstream folder number of each YCB object (``ycb/visual/<id>_<name>``)."""
_PNG = b"\x89PNG\r\n\x1a\n"


# --- the MuJoCo-4 edits ---------------------------------------------------------------------


def mujoco2_numbers(value: str, n: int) -> str:
    """``value`` as MuJoCo 2's XML reader took an ``n``-number attribute: numbers read from a
    stream until one fails to parse (a trailing comma ends the read), the rest left at 0."""
    numbers: list[str] = []
    for token in value.split():
        m = re.match(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", token)
        if not m:
            break
        numbers.append(m.group(0))
        if m.end() != len(token):  # "0.27," : the number is read, the comma stops the stream
            break
    return " ".join((numbers + ["0"] * n)[:n])


_SIZES = {"quat": 4, "pos": 3, "euler": 3, "axisangle": 4, "xyaxes": 6, "zaxis": 3, "size": 3, "rgba": 4}


def migrate_element_tree(root: ET.Element) -> list[str]:
    """Apply edits 1, 2 and 7 in place; returns what was changed (for the record)."""
    changes = []
    for el in root.iter():
        if el.tag == "option" and "apirate" in el.attrib:
            del el.attrib["apirate"]
            changes.append("option: apirate removed")
        for attr, value in list(el.attrib.items()):
            if "," in value and attr in _SIZES:
                el.set(attr, mujoco2_numbers(value, _SIZES[attr]))
                changes.append(f"{el.tag} {el.get('name', '')} {attr}: {value!r} -> {el.get(attr)!r}")
        if "margin" in el.attrib and "gap" in el.attrib:
            old = el.get("margin")
            new = float(old) - float(el.get("gap"))
            el.set("margin", f"{max(new, 0.0):.6g}")
            changes.append(f"{el.tag} {el.get('class', el.get('name', ''))}: margin {old} -> {el.get('margin')}")
    return changes


def _write(tree_root: ET.Element, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.indent(tree_root)
    path.write_text(ET.tostring(tree_root, encoding="unicode") + "\n")


# --- objects ------------------------------------------------------------------------------------


def _axangle_quat(axis: tuple[float, float, float], angle: float) -> str:
    s = np.sin(angle / 2)
    return " ".join(repr(float(v)) for v in (np.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s))


def _vec(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _mug_boxes(body: ET.Element) -> None:
    """dexmv-sim ``build_mug`` at scale 1: a 12-box wall, a three-box handle, a cylinder base."""

    def geom(i: int, kind: str, size, pos, quat: str | None = None) -> None:
        attrs = {"type": kind, "name": f"collision_mug_{i}", "density": "1000", "group": "2", "size": _vec(size),
                 "pos": _vec(pos)}  # fmt: skip
        if quat:
            attrs["quat"] = quat
        ET.SubElement(body, "geom", attrs)

    for i in range(12):
        theta = np.deg2rad(i * 30)
        pos = [0.045 * np.sin(theta) - 0.006, -0.042 * np.cos(theta), 0.0015]
        geom(i + 1, "box", np.array([0.028, 0.005, 0.08]) / 2, pos, _axangle_quat((0, 0, 1), theta))
    handle = np.array([0.025, 0.012, 0.008]) / 2
    geom(13, "box", handle, [0.054, 0, 0.03], _axangle_quat((0, 1, 0), np.deg2rad(40)))
    geom(15, "box", handle, [0.054, 0, -0.02], _axangle_quat((0, 1, 0), np.deg2rad(-40)))
    geom(14, "box", np.array([0.008, 0.012, 0.04]) / 2, [0.062, 0.0, 0.005])
    geom(16, "cylinder", [0.0425, 0.005], [0, 0, -0.033])


def write_object(ycb: Path, name: str, out: Path, version: str | None = None) -> Path:
    """``objects/<name>/<name>[_version].xml`` from dexmv-sim's ``ycb/`` folder (meshes copied)."""
    full = f"{YCB_ID[name]}_{name}"
    dest = out / "objects" / name
    (dest / "visual").mkdir(parents=True, exist_ok=True)
    shutil.copy(ycb / "visual" / full / "textured_simple_blender.msh", dest / "visual")
    tex = ycb / "visual" / full / "texture_map.png"
    has_texture = tex.is_file() and tex.read_bytes()[:8] == _PNG  # LFS pointers and gaps: no texture
    if has_texture:
        shutil.copy(tex, dest / "visual")
    root = ET.Element("mujoco", model=f"ycb_{name}" + (f"_{version}" if version else ""))
    asset = ET.SubElement(root, "asset")
    body = ET.SubElement(ET.SubElement(root, "worldbody"), "body", name=f"{name}_0", pos="0 0 0", quat="1 0 0 0")
    if version == "xml":
        _mug_boxes(body)
    else:
        sub = f"{full}/{version}" if version else full
        pieces = sorted((ycb / "collision" / sub).glob("*.stl"))  # string order, as dexmv-sim's glob sort
        if not pieces:
            raise DataError(f"no collision meshes for {name} under {ycb / 'collision' / sub}")
        rel = Path("collision") / (version or "")
        (dest / rel).mkdir(parents=True, exist_ok=True)
        for i, p in enumerate(pieces, 1):
            shutil.copy(p, dest / rel / p.name)
            ET.SubElement(asset, "mesh", file=str(rel / p.name), name=f"{name}_collision_mesh_{i}", scale="1 1 1")
            ET.SubElement(body, "geom", type="mesh", mesh=f"{name}_collision_mesh_{i}", name=f"collision_{name}_{i}",
                          density="1000", group="2")  # fmt: skip
    ET.SubElement(asset, "mesh", file="visual/textured_simple_blender.msh", name=f"{name}_visual_mesh", scale="1 1 1")
    if has_texture:
        ET.SubElement(asset, "texture", file="visual/texture_map.png", name=f"{name}_texture", type="2d")
        ET.SubElement(asset, "material", name=f"{name}_material", texture=f"{name}_texture")
    else:
        ET.SubElement(asset, "material", name=f"{name}_material", rgba="0.8 0.8 0.8 1")  # edit 5: placeholder
    ET.SubElement(body, "geom", mesh=f"{name}_visual_mesh", group="1", type="mesh", contype="0", conaffinity="0",
                  material=f"{name}_material")  # fmt: skip
    ET.SubElement(body, "joint", type="free", name=f"{name}_joint_0", limited="false", damping="0",
                  frictionloss="0.001", armature="0.001")  # fmt: skip
    path = dest / f"{name}{'_' + version if version else ''}.xml"
    _write(root, path)
    return path


# --- the whole folder ---------------------------------------------------------------------------


def migrate_dexmv_sim(repo: str | os.PathLike[str], out: str | os.PathLike[str],
                      hindex_assets: str | os.PathLike[str] | None = None) -> dict:  # fmt: skip
    """Lay out a dexmv-sim checkout (``repo``: its root) as a MuJoCo-4 asset folder ``out``;
    ``hindex_assets`` is a folder with H-InDex's ``arenas/table_arena_k.xml`` and textures.
    Returns the manifest written to ``out/MANIFEST.json``."""
    repo, out = Path(repo), Path(out)
    src = repo / "hand_imitation" / "env" / "models" / "assets"
    if not (src / "adroit").is_dir():
        raise DataError(f"{repo} is not a dexmv-sim checkout: no hand_imitation/env/models/assets/adroit")
    changes: dict[str, list[str]] = {}
    shutil.copytree(src / "adroit" / "meshes", out / "adroit" / "meshes", dirs_exist_ok=True)
    for xml in sorted((src / "adroit").glob("adroit_*.xml")):
        root = ET.parse(xml).getroot()
        changes[f"adroit/{xml.name}"] = migrate_element_tree(root)
        _write(root, out / "adroit" / xml.name)
    arenas = [src / "arenas" / "table_arena.xml"]
    if hindex_assets:
        arenas += sorted((Path(hindex_assets) / "arenas").glob("table_arena_*.xml"))
    for xml in arenas:
        root = ET.parse(xml).getroot()
        changes[f"arenas/{xml.name}"] = migrate_element_tree(root)
        _write(root, out / "arenas" / xml.name)
    (out / "textures").mkdir(parents=True, exist_ok=True)
    for folder in [src / "textures"] + ([Path(hindex_assets) / "textures"] if hindex_assets else []):
        for png in folder.glob("*.png"):
            shutil.copy(png, out / "textures" / png.name)
    for name, obj in YCB.items():
        for version in obj.versions:
            write_object(src / "ycb", name, out, version)
    from ..demos.mjrl_pickle import expert_arrays

    experts = {}
    for task in EXPERTS:
        pickle_path = repo / "pretrained_model" / f"{task}.pickle"
        if pickle_path.is_file():
            (out / "experts").mkdir(exist_ok=True)
            np.savez(out / "experts" / f"{task}.npz", **expert_arrays(pickle_path))
            experts[task] = f"pretrained_model/{task}.pickle"
    manifest = {"source": DEXMV_SIM, "commit": DEXMV_SIM_COMMIT, "hindex_commit": HINDEX_COMMIT,
                "edits": changes, "experts": experts, "ycb_sizes": YCB_SIZE}  # fmt: skip
    (out / "MANIFEST.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


def _where_assets_are(archive: Path) -> str:
    """The way on for a user who cannot download: assets already usable here, or what to fetch where."""
    from .dexmv_assets import DexMVAssetsNotFoundError, find_assets

    try:
        have = find_assets()
    except DexMVAssetsNotFoundError:
        return (
            f"download {ARCHIVE_URL} on a machine with network, save it as {archive} and run "
            "`hindex-rl assets dexmv` again (or set HINDEX_DEXMV_ASSETS to a migrated asset folder)"
        )
    return f"usable DexMV assets are already in {have} (the DexMV tasks use them; nothing to fetch)"


def fetch_dexmv_assets(dest: str | os.PathLike[str] | None = None) -> Path:
    """Download dexmv-sim (pinned commit) and H-InDex's arenas, migrate them into ``dest``
    (default ``$HINDEX_HOME/dexmv``), atomically: a failed fetch leaves no half folder."""

    dest = Path(dest) if dest else hindex_home() / "dexmv"
    cache = hindex_home() / "downloads" / "dexmv-sim"
    archive = cache / f"{DEXMV_SIM_COMMIT}.zip"
    if not archive.is_file():
        why = "HINDEX_OFFLINE is set" if is_offline() else None
        if why is None and not host_reachable(ARCHIVE_URL):
            why = "no network (its host is unreachable)"
        if why is None:
            try:
                download_url(ARCHIVE_URL, archive)
            except DownloadError as exc:
                why = str(exc)
        if why is not None:
            raise DataError(f"cannot fetch the DexMV assets: {why}; " + _where_assets_are(archive)) from None
    with tempfile.TemporaryDirectory(dir=dest.parent if dest.parent.exists() else None) as tmp:
        tmp_path = Path(tmp)
        with zipfile.ZipFile(archive) as z:
            z.extractall(tmp_path / "src")
        (repo,) = [p for p in (tmp_path / "src").iterdir() if p.is_dir()]
        extra = tmp_path / "hindex"
        for rel in HINDEX_EXTRA:
            download_url(f"{HINDEX_ASSETS_URL}/{rel}", extra / rel)
        staged = tmp_path / "out"
        migrate_dexmv_sim(repo, staged, extra)
        if dest.exists():
            shutil.rmtree(dest)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(staged), dest)
    return dest
