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
3. integer ``<size>`` values for pour (``tasks.dexmv.MUJOCO4_EDITS["size_integers"]``, the pour row's ``hand_size``);
4. pour's water: the MuJoCo-2 ``particle`` composite expanded into 12 bodies with three slide
   joints each, placed as MuJoCo 2's ``MakeParticle`` placed them (``_water``);
5. the 7 missing YCB textures: a grey material (already in ``objects/``);
6. paths made absolute here (the scene is compiled from a string);
7. place-inside's mug: ``margin=0 gap=0.03`` instead of ``margin=gap=0.03``
   (``tasks.dexmv.MUJOCO4_EDITS["place_mug_margin"]``, in the place-inside row; the hand's
   ``DC_Hand`` class is edited in its file).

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

from ..tasks.dexmv import (
    SIMS,
    YCB,
    PlacedObject,
    SceneGeometry,
    ScenePart,
    Site,
    TargetGhost,
    Water,
    WaterTank,
)

TABLE_FULL_SIZE, TABLE_FRICTION = (1.2, 1.2, 0.05), (1, 0.5, 0.01)
TABLE_OFFSET, BOTTOM_POS = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)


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


def _on_table(pos) -> list[float]:
    """A position given with z from the table top, in world coordinates."""
    top = TABLE_OFFSET[2] + BOTTOM_POS[2]
    return [pos[0], pos[1], pos[2] + top]


def _ycb(assets: Path, part: PlacedObject) -> tuple[list[ET.Element], ET.Element]:
    """(assets, body) of ``objects/<obj>/<obj>[_version].xml`` at the part's scale, with its
    ``geom`` attributes on the collision geoms, placed at its ``pos`` / ``quat``."""
    obj, scale = part.obj, part.scale
    name = f"{obj}_{part.version}" if part.version else obj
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
        for k, v in part.geom.items():
            g.set(k, v)
        if YCB[obj].collision_rgba:
            g.set("rgba", YCB[obj].collision_rgba)
    if not part.free:
        for j in body.findall("joint"):
            body.remove(j)
    body.set("pos", _s(_on_table(part.pos)))
    body.set("quat", _s(part.quat))
    return asset, body


def _ghost(part: TargetGhost) -> ET.Element:
    body = ET.Element("body", name="target", pos=_s(part.pos), quat=_s(part.quat))
    ET.SubElement(body, "geom", type="mesh", mesh=f"{part.obj}_visual_mesh", contype="0", conaffinity="0",
                  rgba=f"0 1 0 {part.alpha}")  # fmt: skip
    return body


def _site(part: Site) -> ET.Element:
    """An invisible marker site."""
    return ET.Element("site", name=part.name, size="0.01", group="1", type="sphere", pos=_s(part.pos), rgba="0 1 0 0")


def _tank(part: WaterTank, name: str = "water_tank", thickness: float = 0.006) -> ET.Element:
    """dexmv-sim ``create_water_tank``: five boards, each a visual and a collision box."""
    x, y, z = np.asarray(part.size) / 2
    t = thickness / 2
    body = ET.Element("body", name=name, pos=_s([*part.pos, 0]), quat="1 0 0 0")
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


def _water(part: Water, block=(0.06, 0.06, 0.08), centre=(0, 0, 0.06), ball=0.01) -> list[ET.Element]:
    """Edit 4: the ``particle`` composite as MuJoCo 2's ``MakeParticle`` laid it out:
    body i at offset + spacing * (i - count / 2), with x, y, z slide joints."""
    mug_pos = _on_table(part.pos)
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
    if len(bodies) != part.count:
        raise AssertionError(f"the scene expects {part.count} water particles, the layout gives {len(bodies)}")
    return bodies


def _element(part: ScenePart) -> list[ET.Element]:
    """The MJCF elements of a part that is not a placed object."""
    if isinstance(part, TargetGhost):
        return [_ghost(part)]
    if isinstance(part, Site):
        return [_site(part)]
    if isinstance(part, WaterTank):
        return [_tank(part)]
    if isinstance(part, Water):
        return _water(part)
    raise TypeError(f"a DexMV scene part must be one of {ScenePart}, got {type(part).__name__}")


def build_scene_xml(
    scene: str, assets: str | os.PathLike[str], *, arena: int = 0, geometry: SceneGeometry | None = None
) -> str:
    """The MJCF of ``scene`` (``relocate-<object>``, ``pour``, ``place_inside``) built from the
    components under ``assets``, with absolute file paths. ``geometry``: the tank height (pour)
    and mug scale (place-inside); default the demo-collection scene's (0.08, 1.5), the bundled
    ``scenes/``."""
    assets = Path(assets)
    sim = SIMS.get(scene)
    if sim is None:
        raise ConfigError(f"unknown DexMV scene {scene!r}; the scenes are {', '.join(SIMS)}")
    hand = _load(assets / "adroit" / sim.kind.hand_file)
    if sim.kind.hand_size:
        hand.find("size").attrib.update(sim.kind.hand_size)
    arena_root = _arena(assets, arena)
    objects: list[tuple[list[ET.Element], ET.Element]] = []
    extra: list[ET.Element] = []
    for part in sim.scene_parts(geometry):  # None: the demos scene's geometry
        if isinstance(part, PlacedObject):
            objects.append(_ycb(assets, part))
        else:
            extra += _element(part)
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
