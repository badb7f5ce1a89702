"""Build a DexMV task scene from its components, as dexmv-sim's ``_load_model`` does, for MuJoCo 4.

dexmv-sim composes each scene at run time: the Adroit hand XML, a robosuite ``TableArena``
(``table_full_size=(1.2, 1.2, 0.05)``, ``table_friction=(1, 0.5, 0.01)``,
``table_offset=(0, 0, 1)``, ``bottom_pos=(0, 0, -1)``: table top at z = 0, floor at -1), the
YCB objects and the task bodies, merged into one MJCF. This module does the same from the
asset folder's ``adroit/``, ``arenas/`` and ``objects/<name>/`` files (each object file is a
``YCBObject`` at scale 1), with the parameters H-InDex ran (``stage3_RL/rrl/utils.py``) and the
MuJoCo-4 migrations that the bundled ``scenes/`` carry (asset README, edits 1-7):

1. no ``apirate`` (the component files are already edited);
2. ``frontview``'s quaternion as MuJoCo 2 parsed it (already in ``arenas/``);
3. integer ``<size>`` values for pour (``MIGRATIONS["size_integers"]``);
4. pour's water: the MuJoCo-2 ``particle`` composite expanded into 12 bodies with three slide
   joints each, placed as MuJoCo 2's ``MakeParticle`` placed them (``_water``);
5. the 7 missing YCB textures: a grey material (already in ``objects/``);
6. paths made absolute here (the scene is compiled from a string);
7. place-inside's mug: ``margin=0 gap=0.03`` instead of ``margin=gap=0.03``
   (``MIGRATIONS["place_mug_margin"]``; the hand's ``DC_Hand`` class is edited in its file).

``build_scene_xml`` returns the MJCF text; ``build_scene`` compiles it. A test compiles all
nine scenes this way and compares them with the bundled ``scenes/`` (sizes, bodies, geoms,
margins, cameras).
"""

from __future__ import annotations

import copy
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from hindex_repr.errors import ConfigError, DataError

from ..tasks.dexmv import POUR_PARTICLES, POUR_TANK_POS, POUR_TANK_SIZE, YCB_SIZE, SceneGeometry

TABLE_FULL_SIZE, TABLE_FRICTION = (1.2, 1.2, 0.05), (1, 0.5, 0.01)
TABLE_OFFSET, BOTTOM_POS = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)

YCB_ORIENTATION: dict[str, tuple[float, ...]] = {
    "sugar_box": (1, 0, 0, 0),
    "tomato_soup_can": (1, 0, 0, 0),
    "mustard_bottle": (0.5, 0, 0, 0.866),
    "potted_meat_can": (1, 0, 0, 0),
    "banana": (1, 0, 0, 0),
    "mug": (0.707, 0, 0, 0.707),
    "large_clamp": (0, 0, 0, 1),
    "foam_brick": (1, 0, 0, 0),
}
"""dexmv-sim ``models/objects.py``: each object's resting orientation (w x y z)."""

COLLISION_RGBA = {"mustard_bottle": "0 1 0 1", "sugar_box": "0 0 0 1"}
"""H-InDex's recoloured collision hulls (its ``YCB_OBJECT_COLOR_MAPPING``)."""

RELOCATE_GEOM = {"friction": "1 0.5 0.01", "solref": "-6000 -300", "condim": "4", "margin": "0.003"}
MIGRATIONS = {
    "size_integers": {"njmax": "5000", "nconmax": "20000", "nstack": "5000000"},
    "place_mug_margin": {"margin": "0", "gap": "0.03"},
}

HAND_FILE = {"relocate": "adroit_relocate.xml", "pour": "adroit_pour.xml", "place_inside": "adroit_placement.xml"}


def _s(values) -> str:
    return " ".join(repr(float(v)) if not float(v).is_integer() else str(int(v)) for v in np.ravel(values))


def _absolute(root: ET.Element, base: Path) -> None:
    for el in root.iter():
        f = el.get("file")
        if f and not os.path.isabs(f):
            el.set("file", str((base / f).resolve()))


def _load(path: Path) -> ET.Element:
    if not path.is_file():
        raise DataError(f"DexMV component {path} is missing from the asset folder")
    root = ET.parse(path).getroot()
    _absolute(root, path.parent)
    return root


def _arena(assets: Path, arena: int) -> ET.Element:
    """``TableArena.configure_location`` with H-InDex's sizes, and group-2 geoms recoloured."""
    root = _load(assets / "arenas" / ("table_arena.xml" if arena == 0 else f"table_arena_{arena}.xml"))
    world = root.find("worldbody")
    half = np.asarray(TABLE_FULL_SIZE) / 2
    world.find("./geom[@name='floor']").set("pos", _s(BOTTOM_POS))
    table = world.find("./body[@name='table']")
    table.set("pos", _s(np.array([0, 0, -half[2]]) + TABLE_OFFSET + BOTTOM_POS))
    for name in ("table_collision", "table_visual"):
        table.find(f"./geom[@name='{name}']").set("size", _s(half))
    table.find("./geom[@name='table_collision']").set("friction", _s(TABLE_FRICTION))
    table.find("./site[@name='table_top']").set("pos", _s([0, 0, half[2]]))
    z = (TABLE_OFFSET[2] - half[2]) / 2.0
    for i, (dx, dy) in enumerate(((0.1, 0.1), (-0.1, 0.1), (-0.1, -0.1), (0.1, -0.1)), 1):
        x = np.sign(dx) * half[0] - dx if half[0] > abs(2 * dx) else 0.0
        y = np.sign(dy) * half[1] - dy if half[1] > abs(2 * dy) else 0.0
        leg = table.find(f"./geom[@name='table_leg{i}_visual']")
        leg.set("pos", _s([x, y, -z]))
        leg.set("size", _s([0.025, z]))
    for geom in world.iter("geom"):
        if geom.get("group") == "2":
            geom.set("rgba", "0.5 0.5 0 1")
    return root


def _ycb(assets: Path, obj: str, *, version: str | None, scale: float, geom: dict[str, str],
         pos, quat, free: bool = True) -> tuple[list[ET.Element], ET.Element]:  # fmt: skip
    """(assets, body) of ``objects/<obj>/<obj>[_version].xml`` at ``scale`` with ``geom``
    attributes on its collision geoms, placed at ``pos`` / ``quat`` (z from the table top)."""
    name = f"{obj}_{version}" if version else obj
    root = _load(assets / "objects" / obj / f"{name}.xml")
    asset = list(root.find("asset"))
    body = root.find("worldbody/body")
    for el in asset:
        if el.tag == "mesh":
            el.set("scale", _s([scale] * 3))
    for g in body.findall("geom"):
        if not g.get("name", "").startswith("collision"):
            continue
        if g.get("type") != "mesh":  # the primitive mug (version "xml") is built at scale
            for attr in ("size", "pos"):
                if g.get(attr):
                    g.set(attr, _s(np.array(g.get(attr).split(), float) * scale))
        for k, v in geom.items():
            g.set(k, v)
        if obj in COLLISION_RGBA:
            g.set("rgba", COLLISION_RGBA[obj])
    if not free:
        for j in body.findall("joint"):
            body.remove(j)
    top = TABLE_OFFSET[2] + BOTTOM_POS[2]
    body.set("pos", _s([pos[0], pos[1], pos[2] + top]))
    body.set("quat", _s(quat))
    return asset, body


def _target(obj: str) -> ET.Element:
    size = np.asarray(YCB_SIZE[obj])
    body = ET.Element("body", name="target", pos=_s(size / 2 + [0.05, 0.05, 0.12]), quat=_s(YCB_ORIENTATION[obj]))
    alpha = "0.5" if obj == "large_clamp" else "0.125"  # H-InDex's ghost for the clamp
    ET.SubElement(body, "geom", type="mesh", mesh=f"{obj}_visual_mesh", contype="0", conaffinity="0",
                  rgba=f"0 1 0 {alpha}")  # fmt: skip
    return body


def _tank(height: float, name: str = "water_tank", thickness: float = 0.006) -> ET.Element:
    """dexmv-sim ``create_water_tank``: five boards, each a visual and a collision box."""
    x, y, z = np.asarray([*POUR_TANK_SIZE[:2], height]) / 2
    t = thickness / 2
    body = ET.Element("body", name=name, pos=_s([*POUR_TANK_POS, 0]), quat="1 0 0 0")
    positions = [(0, 0, t), (x - t, 0, z), (0, y - t, z), (-x + t, 0, z), (0, -y + t, z)]
    c = 4 * t
    collision = [(x, y, c), (c, y, z), (x, c, z), (c, y, z), (x, c, z)]
    visual = [(x - 2 * t, y - 2 * t, t), (t, y, z), (x - 2 * t, t, z), (t, y, z), (x - 2 * t, t, z)]
    for i in range(5):
        ET.SubElement(body, "geom", type="box", pos=_s(positions[i]), size=_s(visual[i]), rgba="0.9 0.9 0.3 1",
                      contype="0", conaffinity="0", group="1")  # fmt: skip
        ET.SubElement(body, "geom", type="box", pos=_s(positions[i]), size=_s(collision[i]), group="2",
                      name=f"{name}_{i}")  # fmt: skip
    return body


def _water(mug_pos, block=(0.06, 0.06, 0.08), centre=(0, 0, 0.06), ball=0.01) -> list[ET.Element]:
    """Edit 4: the ``particle`` composite as MuJoCo 2's ``MakeParticle`` laid it out:
    body i at offset + spacing * (i - count / 2), with x, y, z slide joints."""
    spacing = ball + 0.002
    count = (np.asarray(block) / 2 / spacing).astype(np.uint8)
    offset = np.asarray(centre) + np.asarray(mug_pos)
    bodies = []
    for ix in range(count[0]):
        for iy in range(count[1]):
            for iz in range(count[2]):
                name = f"water_particle_{ix}_{iy}_{iz}"
                pos = offset + spacing * (np.array([ix, iy, iz]) - count / 2)
                b = ET.Element("body", name=name, pos=_s(pos))
                for axis, vec in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")):
                    ET.SubElement(b, "joint", name=f"{name}_slide{axis}", type="slide", axis=vec, pos="0 0 0",
                                  group="3", damping="0.01")  # fmt: skip
                ET.SubElement(b, "geom", name=name, type="sphere", condim="1", priority="1", group="0",
                              size=_s([ball]), rgba="0.3216 0.3569 0.9804 0.6")  # fmt: skip
                bodies.append(b)
    if len(bodies) != POUR_PARTICLES:
        raise AssertionError(f"pour expects {POUR_PARTICLES} particles, the layout gives {len(bodies)}")
    return bodies


def build_scene_xml(
    scene: str, assets: str | os.PathLike[str], *, arena: int = 0, geometry: SceneGeometry | None = None
) -> str:
    """The MJCF of ``scene`` (``relocate-<object>``, ``pour``, ``place_inside``) built from the
    components under ``assets``, with absolute file paths. ``geometry``: the tank height (pour)
    and mug scale (place-inside); default the demo-collection scene's (0.08, 1.5), the bundled
    ``scenes/``."""
    assets = Path(assets)
    geo = geometry or SceneGeometry()
    kind = "relocate" if scene.startswith("relocate-") else scene
    if kind not in HAND_FILE:
        raise ConfigError(f"unknown DexMV scene {scene!r}; use relocate-<object>, pour or place_inside")
    hand = _load(assets / "adroit" / HAND_FILE[kind])
    arena_root = _arena(assets, arena)
    objects: list[tuple[list[ET.Element], ET.Element]] = []
    extra: list[ET.Element] = []
    if kind == "relocate":
        obj = scene.removeprefix("relocate-")
        if obj not in YCB_SIZE:
            raise ConfigError(f"unknown relocate object {obj!r}; use one of {sorted(YCB_SIZE)}")
        objects.append(_ycb(assets, obj, version="v0" if obj == "mug" else None, scale=0.8, geom=RELOCATE_GEOM,
                            pos=(0, 0, YCB_SIZE[obj][2] / 2), quat=YCB_ORIENTATION[obj]))  # fmt: skip
        extra.append(_target(obj))
    elif kind == "pour":
        mug_pos = (0.22 + POUR_TANK_POS[0], 0.0 + POUR_TANK_POS[1], YCB_SIZE["mug"][2] / 2)
        objects.append(_ycb(assets, "mug", version="v2", scale=1.0, geom={"condim": "4", "margin": "0.003"},
                            pos=mug_pos, quat=(0.707, 0, 0, 0.707)))  # fmt: skip
        site = [POUR_TANK_POS[0] + 0.05, POUR_TANK_POS[1], geo.tank_height + 0.12]
        extra.append(ET.Element("site", name="pouring_site", size="0.01", group="1", type="sphere", pos=_s(site),
                                rgba="0 1 0 0"))  # fmt: skip
        extra.append(_tank(geo.tank_height))
        extra += _water([float(v) for v in objects[0][1].get("pos").split()])
        hand.find("size").attrib.update(MIGRATIONS["size_integers"])
    else:
        objects.append(_ycb(assets, "banana", version=None, scale=0.8, geom={"condim": "4"},
                            pos=(0, 0.1, YCB_SIZE["banana"][2] * 0.8 / 2), quat=(0.707, 0, 0, 0.707)))  # fmt: skip
        k = geo.mug_scale
        objects.append(_ycb(assets, "mug", version="xml", scale=k, geom=MIGRATIONS["place_mug_margin"],
                            pos=(0, 0, YCB_SIZE["mug"][2] * k / 2), quat=(1, 0, 0, 0), free=False))  # fmt: skip
    asset, world = hand.find("asset"), hand.find("worldbody")
    for el in arena_root.find("asset"):
        asset.append(el)
    for el in arena_root.find("worldbody"):
        world.append(el)
    names = {el.get("name") for el in asset}
    for obj_assets, body in objects:
        for el in obj_assets:
            if el.get("name") not in names:
                asset.append(copy.deepcopy(el))
                names.add(el.get("name"))
        world.append(body)
    for el in extra:
        world.append(el)
    return ET.tostring(hand, encoding="unicode")


def build_scene(
    scene: str, assets: str | os.PathLike[str], *, arena: int = 0, geometry: SceneGeometry | None = None
) -> mujoco.MjModel:
    """``build_scene_xml`` compiled."""
    xml = build_scene_xml(scene, assets, arena=arena, geometry=geometry)
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise DataError(f"the DexMV scene {scene!r} built from {assets} does not compile: {exc}") from exc
