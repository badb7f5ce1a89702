"""The DexMV suite: pour, place-inside and relocate with seven YCB objects.

Numbers come from the code the paper ran (YanjieZe/H-InDex, ``third_party/dexmv-sim`` and
``stage3_RL``):

- env parameters: ``stage3_RL/rrl/utils.py`` (relocate ``object_scale=0.8``,
  ``randomness_scale=0.25``; pour tank 0.15 x 0.15 x 0.08; place-inside banana 0.8, mug 1.5),
  the parameters the bundled scenes were generated with;
- scenes, rewards, resets and observations: ``hand_imitation/env/environments/{ycb_relocate,
  mug_pour_water, mug_place_object}_env.py``;
- success: ``stage3_RL/mjrl/mjrl/samplers/core.py`` ~127-147, which scores DexMV episodes by
  ``goal_measurement`` on at least 10 steps (relocate distance <= 0.1 m, pour water fraction
  >= 0.3, place-inside banana-mug xy distance <= 0.1 m). The envs' own ``compute_success``
  (place-inside: final xy < 0.4) is not what the paper's numbers used;
- cameras, demos, iterations and EMA momenta: ``stage3_RL/examples/config/dexmv/*_dapg.yaml``
  (200 trajectories x 100 steps per iteration; the paper's Table 4).

What the three families do differently is one ``DexMVKind`` each (``RELOCATE_KIND``,
``POUR_KIND``, ``PLACE_INSIDE_KIND``): the scene's parts, the target the observation measures
against, the reset ranges, the reward and the goal. ``hindex_rl.envs.dexmv`` and
``hindex_rl.envs.dexmv_scenes`` read these objects and hold the MuJoCo mechanics only.

Importing this module registers the rows; it does not import mujoco.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .spec import DemoSources, PaperDefaults, RewardFn, SuccessRule, TaskSpec, register_task

Kind = Literal["relocate", "pour", "place_inside"]


@dataclass(frozen=True)
class YCBObject:
    """One YCB object as dexmv-sim's ``models/objects.py`` describes it."""

    ycb_id: str
    """The YCB dataset number: the upstream folders are ``<ycb_id>_<name>``."""
    size: tuple[float, float, float]
    """The unscaled bounding box (m), used by the rewards and the relocate target."""
    orientation: tuple[float, ...]
    """The resting orientation (w x y z)."""
    collision_rgba: str | None = None
    """H-InDex's recoloured collision hulls (its ``YCB_OBJECT_COLOR_MAPPING``), or None."""
    versions: tuple[str | None, ...] = (None,)
    """The object files the scenes read: ``None`` is ``<name>.xml``, ``v`` is ``<name>_<v>.xml``
    (the mug's mesh versions v0-v2 and ``xml``, dexmv-sim's primitive ``build_mug``)."""


YCB: dict[str, YCBObject] = {
    "sugar_box": YCBObject("004", (0.0495, 0.0940, 0.1760), (1, 0, 0, 0), "0 0 0 1"),
    "tomato_soup_can": YCBObject("005", (0.0677, 0.0679, 0.1018), (1, 0, 0, 0)),
    "mustard_bottle": YCBObject("006", (0.0576, 0.0959, 0.1913), (0.5, 0, 0, 0.866), "0 1 0 1"),
    "potted_meat_can": YCBObject("010", (0.0576, 0.1015, 0.0835), (1, 0, 0, 0)),
    "banana": YCBObject("011", (0.1088, 0.1784, 0.0366), (1, 0, 0, 0)),
    "mug": YCBObject("025", (0.1169, 0.0930, 0.0813), (0.707, 0, 0, 0.707), versions=("v0", "v1", "v2", "xml")),
    "large_clamp": YCBObject("051", (0.1659, 0.1216, 0.0364), (0, 0, 0, 1)),
    "foam_brick": YCBObject("061", (0.05263, 0.077842, 0.051131), (1, 0, 0, 0)),
}
"""The eight YCB objects the DexMV tasks use."""

YCB_SIZE: dict[str, tuple[float, float, float]] = {name: o.size for name, o in YCB.items()}
"""Unscaled YCB bounding boxes by name (``YCB[name].size``)."""

RELOCATE_RANDOMNESS = 0.25
RELOCATE_OBJECT_SCALE, PLACE_OBJECT_SCALE, PLACE_MUG_SCALE = 0.8, 0.8, 1.5
POUR_TANK_SIZE, POUR_TANK_POS, POUR_MUG_OFFSET = (0.15, 0.15, 0.08), (-0.08, -0.1), (0.22, 0.0)
POUR_PARTICLES = 12

MUJOCO4_EDITS: dict[str, dict[str, str]] = {
    "size_integers": {"njmax": "5000", "nconmax": "20000", "nstack": "5000000"},
    "place_mug_margin": {"margin": "0", "gap": "0.03"},
}
"""The asset README's edits 3 and 7 that the scenes carry: integer ``<size>`` values for pour's
hand file, and place-inside's mug at ``margin=0 gap=0.03`` instead of ``margin=gap=0.03``."""


@dataclass(frozen=True)
class SceneGeometry:
    """The task-body sizes one of a DexMV task's scenes is built with."""

    tank_height: float = POUR_TANK_SIZE[2]
    """Pour: the water tank's height (its walls; the in-tank test is z < height / 2; the pouring
    site is 0.12 above it)."""
    mug_scale: float = PLACE_MUG_SCALE
    """Place-inside: the mug's scale (its top enters the reward's lift terms)."""
    source: str = ""
    """The release file and line this geometry was read from."""


SCENES = ("demos", "rl")
"""A DexMV task's two scenes: ``demos`` (where the demos are collected) and ``rl`` (where RL
trajectories and evaluation episodes run)."""

_SAME = {"demos": SceneGeometry(source="stage3_RL/rrl/utils.py make_env"), "rl": SceneGeometry(source="same")}


# --- a scene's parts: what the scene builder adds to the hand and the table arena ----------


@dataclass(frozen=True)
class PlacedObject:
    """A YCB object file (``objects/<obj>/<obj>[_version].xml``) placed on the table."""

    obj: str
    version: str | None
    scale: float
    geom: Mapping[str, str]
    """Attributes set on its collision geoms."""
    pos: tuple[float, float, float]
    """Position, z measured from the table top."""
    quat: tuple[float, ...]
    free: bool = True
    """Whether it keeps its free joint (False: fixed to the world)."""


@dataclass(frozen=True)
class TargetGhost:
    """Relocate's ``target`` body: a non-colliding green copy of the object's visual mesh."""

    obj: str
    pos: tuple[float, ...]
    quat: tuple[float, ...]
    alpha: float


@dataclass(frozen=True)
class Site:
    """A named site on the world body."""

    name: str
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class WaterTank:
    """dexmv-sim's ``create_water_tank``: a five-board open box at ``pos`` (x, y on the table)."""

    size: tuple[float, float, float]
    pos: tuple[float, float]


@dataclass(frozen=True)
class Water:
    """Pour's water: ``count`` particles laid out as MuJoCo 2's ``particle`` composite laid them,
    in a block centred on ``pos`` (z from the table top) shifted by the composite's offset."""

    pos: tuple[float, float, float]
    count: int


ScenePart = PlacedObject | TargetGhost | Site | WaterTank | Water


@dataclass(frozen=True)
class DexMVKind:
    """Everything one DexMV task family does differently from the others.

    ``env`` arguments are a ``DexMVEnv`` (``.model``, ``.data`` and the ids it looked up:
    ``palm_site``, ``obj_body``, ``target_body``, ``target_site``, ``particle_bodies``)."""

    name: Kind
    hand_file: str
    """The Adroit hand XML in the assets' ``adroit/``."""
    parts: Callable[[DexMVSim, SceneGeometry], tuple[ScenePart, ...]]
    """The bodies and sites the scene adds to the hand and the arena, in order."""
    target: tuple[Literal["body", "site"], str]
    """What the observation's palm-target and obj-target vectors measure against."""
    randomise: Callable[[Any, Callable[..., Any]], None]
    """The release's ``_reset_internal``: ``randomise(env, uniform)`` writes the reset state."""
    reward: RewardFn
    goal: str
    """The per-step goal, in words."""
    reached: Callable[[float], bool]
    """Whether a ``goal_measurement`` meets the goal."""
    measure: Callable[[Any], float]
    """What the paper's sampler thresholds (distance or water fraction)."""
    hand_size: Mapping[str, str] = field(default_factory=dict)
    """Attributes set on the hand file's ``<size>`` (the MuJoCo-4 edits)."""
    particles: int = 0
    """Water particles (the model's last bodies)."""
    movable_target: bool = False
    """The target body moves at each reset and is part of the saved state (``target_pos``)."""
    object_quat: bool = True
    """The observation ends with the object's quaternion (w x y z)."""

    @property
    def state_dim(self) -> int:
        """qpos[:30] and three 3-d vectors, plus the object's quaternion where observed."""
        return 39 + 4 * self.object_quat

    @property
    def init_keys(self) -> tuple[str, ...]:
        """The keys of a demo's initial state."""
        return ("qpos", "qvel", "target_pos") if self.movable_target else ("qpos", "qvel")


@dataclass(frozen=True)
class DexMVSim:
    """What the DexMV env reads from a task row."""

    scene: str
    """Scene file stem in the assets' ``scenes/`` (``relocate-mug``, ``pour``, ``place_inside``)."""
    kind: DexMVKind
    obj: str
    """The manipulated YCB object (banana for place-inside, mug for pour)."""
    expert: str
    """Expert file stem in the assets' ``experts/``."""
    geometry: Mapping[str, SceneGeometry] = field(default_factory=lambda: dict(_SAME))
    """The scene's geometry by role (``SCENES``). The release builds pour and place-inside two
    ways: its demos in ``make_env``'s, every RL trajectory and evaluation episode in
    ``do_rollout``'s (the sampler receives the env id, a string)."""
    demo_length: int = 200
    """Steps of a demo as the release collected it (``config/dexmv/*_dapg.yaml`` ``episode_length``:
    200, pour 100); RL episodes are 100 steps (``horizon``)."""

    @property
    def object_body(self) -> str:
        return f"{self.obj}_0"

    def scene_parts(self, geometry: SceneGeometry | None = None) -> tuple[ScenePart, ...]:
        """The parts of this task's scene built with ``geometry`` (default: the demos' scene)."""
        return self.kind.parts(self, geometry or self.geometry["demos"])


# --- the maths the families share (``env`` is a DexMVEnv) -----------------------------------


def _palm(env) -> np.ndarray:
    return env.data.site_xpos[env.palm_site].copy()


def _obj(env) -> np.ndarray:
    return env.data.xpos[env.obj_body].copy()


def _target(env) -> np.ndarray:
    """Relocate: the target body; pour: ``pouring_site``; place-inside: the mug body."""
    if env.task_spec.sim.kind.target[0] == "site":
        return env.data.site_xpos[env.target_site].copy()
    return env.data.xpos[env.target_body].copy()


def observe_state(env) -> np.ndarray:
    """The experts' observation: qpos[:30], palm-obj, palm-target, obj-target (+ obj quat wxyz)."""
    palm, obj, target = _palm(env), _obj(env), _target(env)
    parts = [env.data.qpos[:30], palm - obj, palm - target, obj - target]
    if env.task_spec.sim.kind.object_quat:
        parts.append(env.data.xquat[env.obj_body])
    return np.concatenate(parts)


def goal_measurement(env) -> float:
    """What the paper's sampler thresholds: distance (relocate, place-inside) or water fraction."""
    return env.task_spec.sim.kind.measure(env)


def _distance(env) -> float:
    return float(np.linalg.norm(_obj(env) - _target(env)))


def _xy_distance(env) -> float:
    return float(np.linalg.norm(_obj(env)[:2] - _target(env)[:2]))


def _water_fraction(env) -> float:
    return float(particles_in_tank(env).mean())


def geometry(env) -> SceneGeometry:
    """The geometry ``env``'s scene was built with (its ``geometry`` attribute, else the demos')."""
    return getattr(env, "geometry", None) or env.task_spec.sim.geometry["demos"]


def _over_tank(p: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Which points lie above the table inside the tank's xy footprint (grown by ``margin``)."""
    half, centre = np.asarray(POUR_TANK_SIZE[:2]) / 2 + margin, np.asarray(POUR_TANK_POS)
    return np.all((p[:, :2] < centre + half) & (p[:, :2] > centre - half), axis=1) & (p[:, 2] > 0)


def particles_in_tank(env) -> np.ndarray:
    """Which water particles are inside the tank (the release's ``check_success_particles``)."""
    p = env.data.xpos[env.particle_bodies]
    return _over_tank(p) & (p[:, 2] < geometry(env).tank_height / 2)


def _particles_in_mug(env) -> np.ndarray:
    rot = env.data.xmat[env.obj_body].reshape(3, 3)
    local = (env.data.xpos[env.particle_bodies] - _obj(env)) @ rot  # world -> mug frame
    half = np.asarray(YCB_SIZE["mug"]) / 2
    inside = np.all((local[:, :2] < half[:2]) & (local[:, :2] > -half[:2]), axis=1)
    return inside & (local[:, 2] < half[2] + 0.05) & (local[:, 2] > -half[2])


def _particles_above_tank(env, margin: float = 0.01) -> np.ndarray:
    return _over_tank(env.data.xpos[env.particle_bodies], margin)


def relocate_reward(env) -> float:
    """dexmv-sim ``YCBRelocate.reward``: reach, contact, lift, carry to the target."""
    obj, palm, target = _obj(env), _palm(env), _target(env)
    r = -0.1 * float(np.linalg.norm(palm - obj))
    if env.in_contact():
        r += 0.1
        lift = max(min(obj[2], target[2]) - YCB_SIZE[env.task_spec.sim.obj][2] / 2.0, 0.0)
        r += 50 * lift
        if lift > 0.015:
            d = float(np.linalg.norm(obj - target))
            r += 2.0 - 0.5 * float(np.linalg.norm(palm - target)) - 1.5 * d
            if d < 0.1:
                r += 1 / (d + 0.01)
    return r


def pour_reward(env) -> float:
    """dexmv-sim ``WaterPouringEnv.reward``: relocate the mug to the pouring site, tilt, pour."""
    obj, palm, target = _obj(env), _palm(env), _target(env)
    dropping = ~_particles_in_mug(env) & ~_particles_above_tank(env)
    r = -0.1 * float(np.linalg.norm(palm - obj))
    if env.in_contact():
        r += 0.1
        lift = max(min(obj[2], target[2]) - YCB_SIZE["mug"][2] / 2.0, 0.0)
        r += 50 * lift
        if lift > 0.06:
            d = float(np.linalg.norm(obj - target))
            r += 2.0 - 0.5 * float(np.linalg.norm(palm - target)) - 1.5 * d
            if d < 0.05:
                r += 1 / max(d, 0.03)
                z_axis_z = float(env.data.xmat[env.obj_body].reshape(3, 3)[2, 2])
                r += float(np.arccos(np.clip(z_axis_z, -1.0, 1.0))) * 100
                r += float(particles_in_tank(env).sum()) * 100 / POUR_PARTICLES
    return r - 0.1 * float(dropping.mean())


def place_inside_reward(env) -> float:
    """dexmv-sim ``MugPlaceObjectEnv.reward``: lift the banana over the mug, upright, and drop it in."""
    obj, palm = _obj(env), _palm(env)
    mug_top = _target(env) + np.array([0.0, 0.0, YCB_SIZE["mug"][2] / 2 * geometry(env).mug_scale])
    contact = env.in_contact()
    max_lift = mug_top[2] + YCB_SIZE["banana"][1] * PLACE_OBJECT_SCALE / 3
    r = -0.1 * float(np.linalg.norm(palm - obj))
    dxy = float(np.linalg.norm(obj[:2] - mug_top[:2]))
    vertical = float(np.arccos(np.clip(env.data.xmat[env.obj_body].reshape(3, 3)[2, 1], -1.0, 1.0)))
    lift = max(min(obj[2], max_lift) - YCB_SIZE["banana"][2] / 2.0, 0.0)
    if contact:
        r += 0.2 + lift * 2
        if lift > mug_top[2]:
            r += 0.2 - 0.5 * float(np.linalg.norm(palm[:2] - mug_top[:2])) - dxy
            if dxy < 0.05:
                r += 0.5 + (np.pi / 2 - vertical) * 0.5
            if dxy < 0.03:
                r += 0.3
    if dxy < 0.03 and vertical < np.deg2rad(45):
        r += (max_lift - lift) * 12
        if lift < (mug_top[2] + max_lift) / 2:
            r += 0.5 + (np.pi / 2 - float(np.abs(env.data.qpos[6:30]).mean())) * 2
        if not contact or lift <= mug_top[2]:
            r += 1 - dxy + 0.5 + (np.pi / 2 - vertical) * 0.5
        if not contact:
            r += 1.2 + 2 * lift
    return r


# --- the three families -----------------------------------------------------------------------


def _relocate_parts(sim: DexMVSim, geometry: SceneGeometry) -> tuple[ScenePart, ...]:
    obj = YCB[sim.obj]
    ghost = np.asarray(obj.size) / 2 + [0.05, 0.05, 0.12]
    return (
        PlacedObject(
            sim.obj,
            "v0" if sim.obj == "mug" else None,
            RELOCATE_OBJECT_SCALE,
            {"friction": "1 0.5 0.01", "solref": "-6000 -300", "condim": "4", "margin": "0.003"},
            (0, 0, obj.size[2] / 2),
            obj.orientation,
        ),
        TargetGhost(sim.obj, tuple(ghost), obj.orientation, 0.5 if sim.obj == "large_clamp" else 0.125),
    )


def _relocate_reset(env, u) -> None:
    s, qpos = RELOCATE_RANDOMNESS, env.data.qpos
    qpos[30] = u(0.15, 0.15) * s - 0.1  # (sic) a constant: x = -0.0625
    qpos[31] = u(-0.15, 0.15) * s
    env.model.body_pos[env.target_body] = (u(-0.30, 0.10), u(-0.15, 0.15), u(0.15, 0.25))


def _pour_parts(sim: DexMVSim, geometry: SceneGeometry) -> tuple[ScenePart, ...]:
    mug = (POUR_MUG_OFFSET[0] + POUR_TANK_POS[0], POUR_MUG_OFFSET[1] + POUR_TANK_POS[1], YCB["mug"].size[2] / 2)
    return (
        PlacedObject("mug", "v2", 1.0, {"condim": "4", "margin": "0.003"}, mug, (0.707, 0, 0, 0.707)),
        Site("pouring_site", (POUR_TANK_POS[0] + 0.05, POUR_TANK_POS[1], geometry.tank_height + 0.12)),
        WaterTank((*POUR_TANK_SIZE[:2], geometry.tank_height), POUR_TANK_POS),
        Water(mug, POUR_PARTICLES),
    )


def _pour_reset(env, u) -> None:
    qpos = env.data.qpos
    offset = np.array([u(-0.06, 0.04), u(0.0, 0.1)])
    n3 = 3 * POUR_PARTICLES
    qpos[-n3 - 7 : -n3 - 5] = offset + np.asarray(POUR_MUG_OFFSET) + np.asarray(POUR_TANK_POS)
    qpos[-n3:] = np.tile([offset[0], offset[1], 0.0], POUR_PARTICLES)


def _place_inside_parts(sim: DexMVSim, geometry: SceneGeometry) -> tuple[ScenePart, ...]:
    k, banana = geometry.mug_scale, YCB["banana"].size
    return (
        PlacedObject(
            "banana",
            None,
            PLACE_OBJECT_SCALE,
            {"condim": "4"},
            (0, 0.1, banana[2] * PLACE_OBJECT_SCALE / 2),
            (0.707, 0, 0, 0.707),
        ),
        PlacedObject(
            "mug",
            "xml",
            k,
            MUJOCO4_EDITS["place_mug_margin"],
            (0, 0, YCB["mug"].size[2] * k / 2),
            (1, 0, 0, 0),
            free=False,
        ),
    )


def _place_inside_reset(env, u) -> None:
    qpos = env.data.qpos
    qpos[30] = u(-0.15, 0.15)
    qpos[31] = u(0.0, 0.1) + 0.1


RELOCATE_KIND = DexMVKind(
    "relocate", "adroit_relocate.xml", _relocate_parts, ("body", "target"), _relocate_reset, relocate_reward,
    "object within 0.1 m of the target", lambda env: _distance(env) <= 0.1, _distance,
    movable_target=True, object_quat=False,
)  # fmt: skip
POUR_KIND = DexMVKind(
    "pour", "adroit_pour.xml", _pour_parts, ("site", "pouring_site"), _pour_reset, pour_reward,
    ">= 30% of the water in the tank", lambda env: _water_fraction(env) >= 0.3, _water_fraction,
    hand_size=MUJOCO4_EDITS["size_integers"], particles=POUR_PARTICLES,
)  # fmt: skip
PLACE_INSIDE_KIND = DexMVKind(
    "place_inside", "adroit_placement.xml", _place_inside_parts, ("body", "mug_0"), _place_inside_reset,
    place_inside_reward, "banana within 0.1 m (xy) of the mug", lambda env: _xy_distance(env) <= 0.1, _xy_distance,
)  # fmt: skip


def _dexmv(
    name: str, sim: DexMVSim, camera: str, *, trajectories: int, iterations: int, momentum: float, demos: int
) -> TaskSpec:
    kind = sim.kind
    return register_task(
        TaskSpec(
            name=name,
            suite="dexmv",
            builder="hindex_rl.envs.dexmv:DexMVEnv",
            horizon=100,
            cameras=(camera,),
            proprio_dim=30,
            state_dim=kind.state_dim,
            act_dim=30,
            goal=kind.reached,
            success=SuccessRule(kind.goal, 10, at_least=True),
            rewards={"paper": kind.reward},
            defaults=PaperDefaults(
                trajectories=trajectories, iterations=iterations, ema_momentum=momentum, num_demos=demos
            ),
            demos=DemoSources(
                init_keys=kind.init_keys,
                files={"expert": (f"{name}_expert_demos.npz",)},
                expert_policy=(f"dexmv/experts/{sim.expert}.npz", f"experts/{sim.expert}.npz"),
                construction="release",  # examples/train_dexmv.py:187-252
            ),
            sim=sim,
            notes="DexMV (Qin et al. 2022) on MuJoCo 4; the paper's 100-step episodes, no early termination.",
        )
    )


DEMO_ENV = (
    "stage3_RL/rrl/utils.py:32,34 (make_env) and examples/train_dexmv.py:148-151: the env that collects the demos"
)
RL_ENV = (
    "stage3_RL/mjrl/mjrl/samplers/core.py:50,52 (do_rollout's env built from the env id, which every RL trajectory "
    "and evaluation episode goes through: algos/batch_reinforce.py:73,80-82, utils/train_agent.py:117-118)"
)
POUR_GEOMETRY = {
    "demos": SceneGeometry(tank_height=0.08, source=DEMO_ENV),
    "rl": SceneGeometry(tank_height=0.12, source=RL_ENV),
}
PLACE_GEOMETRY = {
    "demos": SceneGeometry(mug_scale=1.5, source=DEMO_ENV),
    "rl": SceneGeometry(mug_scale=1.7, source=RL_ENV),
}
POUR = _dexmv("pour", DexMVSim("pour", POUR_KIND, "mug", "pour", POUR_GEOMETRY, demo_length=100), "backview",
              trajectories=200, iterations=400, momentum=0.0, demos=50)  # fmt: skip
PLACE_INSIDE_SIM = DexMVSim("place_inside", PLACE_INSIDE_KIND, "banana", "place_inside", PLACE_GEOMETRY)
PLACE_INSIDE = _dexmv("place_inside", PLACE_INSIDE_SIM, "backview",
                      trajectories=200, iterations=300, momentum=0.001, demos=50)  # fmt: skip

RELOCATE_OBJECTS: dict[str, tuple[str, int, float, int]] = {
    # object: (camera, iterations, EMA momentum, demos), from config/dexmv/relocate-<object>_dapg.yaml
    "foam_brick": ("frontview", 100, 0.01, 25),
    "sugar_box": ("sideview", 300, 0.001, 25),
    "mug": ("backview", 100, 0.0, 25),
    "mustard_bottle": ("backview", 100, 0.001, 25),
    "tomato_soup_can": ("backview", 100, 0.01, 25),
    "potted_meat_can": ("backview", 100, 0.0, 25),
    "large_clamp": ("frontview", 400, 0.01, 50),
}
RELOCATE = {
    obj: _dexmv(
        f"relocate_{obj}",
        DexMVSim(f"relocate-{obj}", RELOCATE_KIND, obj, f"relocate-{obj}"),
        cam,
        trajectories=200,
        iterations=iters,
        momentum=m,
        demos=n,
    )
    for obj, (cam, iters, m, n) in RELOCATE_OBJECTS.items()
}

TASKS: tuple[TaskSpec, ...] = (POUR, PLACE_INSIDE, *RELOCATE.values())
"""The suite's rows, in registration order."""
SIMS: dict[str, DexMVSim] = {t.sim.scene: t.sim for t in TASKS}
"""Each task's ``DexMVSim`` by scene name (``relocate-<object>``, ``pour``, ``place_inside``)."""
EXPERTS: tuple[str, ...] = tuple(t.sim.expert for t in TASKS)
"""The expert file stems the suite's tasks read (dexmv-sim's ``pretrained_model/<stem>.pickle``)."""
