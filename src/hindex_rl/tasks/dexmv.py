"""The DexMV suite: pour, place-inside and relocate with seven YCB objects.

Numbers come from the code the paper ran (YanjieZe/H-InDex, ``third_party/dexmv-sim`` and
``stage3_RL``):

- env parameters: ``stage3_RL/rrl/utils.py`` (relocate ``object_scale=0.8``,
  ``randomness_scale=0.25``; pour tank 0.15 x 0.15 x 0.08; place-inside banana 0.8, mug 1.5),
  the parameters the bundled scenes were generated with;
- rewards, resets and observations: ``hand_imitation/env/environments/{ycb_relocate,
  mug_pour_water, mug_place_object}_env.py``;
- success: ``stage3_RL/mjrl/mjrl/samplers/core.py`` ~127-147, which scores DexMV episodes by
  ``goal_measurement`` on at least 10 steps (relocate distance <= 0.1 m, pour water fraction
  >= 0.3, place-inside banana-mug xy distance <= 0.1 m). The envs' own ``compute_success``
  (place-inside: final xy < 0.4) is not what the paper's numbers used;
- cameras, demos, iterations and EMA momenta: ``stage3_RL/examples/config/dexmv/*_dapg.yaml``
  (200 trajectories x 100 steps per iteration; the paper's Table 4).

Importing this module registers the rows; it does not import mujoco.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .spec import DemoSources, PaperDefaults, SuccessRule, TaskSpec, register_task

Kind = Literal["relocate", "pour", "place_inside"]

YCB_SIZE: dict[str, tuple[float, float, float]] = {
    "sugar_box": (0.0495, 0.0940, 0.1760),
    "tomato_soup_can": (0.0677, 0.0679, 0.1018),
    "mustard_bottle": (0.0576, 0.0959, 0.1913),
    "potted_meat_can": (0.0576, 0.1015, 0.0835),
    "banana": (0.1088, 0.1784, 0.0366),
    "mug": (0.1169, 0.0930, 0.0813),
    "large_clamp": (0.1659, 0.1216, 0.0364),
    "foam_brick": (0.05263, 0.077842, 0.051131),
}
"""Unscaled YCB bounding boxes (dexmv-sim ``models/objects.py``), used by the rewards."""

RELOCATE_RANDOMNESS = 0.25
PLACE_OBJECT_SCALE, PLACE_MUG_SCALE = 0.8, 1.5
POUR_TANK_SIZE, POUR_TANK_POS, POUR_MUG_OFFSET = (0.15, 0.15, 0.08), (-0.08, -0.1), (0.22, 0.0)
POUR_PARTICLES = 12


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


@dataclass(frozen=True)
class DexMVSim:
    """What the DexMV env reads from a task row."""

    scene: str
    """Scene file stem in the assets' ``scenes/`` (``relocate-mug``, ``pour``, ``place_inside``)."""
    kind: Kind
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


# --- per-kind maths (``env`` is a DexMVEnv: ``.model``, ``.data`` and cached ids) -----------


def _palm(env) -> np.ndarray:
    return env.data.site_xpos[env.palm_site].copy()


def _obj(env) -> np.ndarray:
    return env.data.xpos[env.obj_body].copy()


def _target(env) -> np.ndarray:
    """Relocate: the target body; pour: ``pouring_site``; place-inside: the mug body."""
    if env.task_spec.sim.kind == "pour":
        return env.data.site_xpos[env.target_site].copy()
    return env.data.xpos[env.target_body].copy()


def observe_state(env) -> np.ndarray:
    """The experts' observation: qpos[:30], palm-obj, palm-target, obj-target (+ obj quat wxyz)."""
    palm, obj, target = _palm(env), _obj(env), _target(env)
    parts = [env.data.qpos[:30], palm - obj, palm - target, obj - target]
    if env.task_spec.sim.kind != "relocate":
        parts.append(env.data.xquat[env.obj_body])
    return np.concatenate(parts)


def goal_measurement(env) -> float:
    """What the paper's sampler thresholds: distance (relocate, place-inside) or water fraction."""
    kind = env.task_spec.sim.kind
    if kind == "relocate":
        return float(np.linalg.norm(_obj(env) - _target(env)))
    if kind == "place_inside":
        return float(np.linalg.norm(_obj(env)[:2] - _target(env)[:2]))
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


REWARDS = {"relocate": relocate_reward, "pour": pour_reward, "place_inside": place_inside_reward}
GOALS: dict[str, tuple[str, Any]] = {
    "relocate": ("object within 0.1 m of the target", lambda env: goal_measurement(env) <= 0.1),
    "pour": (">= 30% of the water in the tank", lambda env: goal_measurement(env) >= 0.3),
    "place_inside": ("banana within 0.1 m (xy) of the mug", lambda env: goal_measurement(env) <= 0.1),
}


def _dexmv(
    name: str, sim: DexMVSim, camera: str, *, trajectories: int, iterations: int, momentum: float, demos: int
) -> TaskSpec:
    goal_text, goal = GOALS[sim.kind]
    return register_task(
        TaskSpec(
            name=name,
            suite="dexmv",
            builder="hindex_rl.envs.dexmv:DexMVEnv",
            horizon=100,
            cameras=(camera,),
            proprio_dim=30,
            state_dim=39 if sim.kind == "relocate" else 43,
            act_dim=30,
            goal=goal,
            success=SuccessRule(goal_text, 10, at_least=True),
            rewards={"paper": REWARDS[sim.kind]},
            defaults=PaperDefaults(
                trajectories=trajectories, iterations=iterations, ema_momentum=momentum, num_demos=demos
            ),
            demos=DemoSources(
                init_keys=("qpos", "qvel", "target_pos") if sim.kind == "relocate" else ("qpos", "qvel"),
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
POUR = _dexmv("pour", DexMVSim("pour", "pour", "mug", "pour", POUR_GEOMETRY, demo_length=100), "backview",
              trajectories=200, iterations=400, momentum=0.0, demos=50)  # fmt: skip
PLACE_INSIDE_SIM = DexMVSim("place_inside", "place_inside", "banana", "place_inside", PLACE_GEOMETRY)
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
        DexMVSim(f"relocate-{obj}", "relocate", obj, f"relocate-{obj}"),
        cam,
        trajectories=200,
        iterations=iters,
        momentum=m,
        demos=n,
    )
    for obj, (cam, iters, m, n) in RELOCATE_OBJECTS.items()
}
