"""The four Adroit tasks exactly as the paper used them: horizons, cameras, proprioception,
rewards, success rules and per-task run settings, one registry row each.

Rewards: the paper's runs used the RRL fork's "sparse" rewards for door, hammer and pen and
the dense reward for relocate; episode returns are only comparable under the same reward.
The door reward of the fork (and so the paper's) is hinge-only: it has no reach term.
Relocate's paper reward is mj_envs v0's dense reward: gymnasium-robotics 1.4.2's v1 flips
the sign of its 0.1 * ||palm - object|| reach term (fixed upstream only in v2). ``v0`` is
mj_envs v0's dense reward for every task (the DAPG paper's), with the reach terms' sign as
v0 had it; ``dense`` is gymnasium-robotics' own. ``sparse`` is the RRL fork's
``USE_SPARSE_REWARDS`` reward (ShahRutav/mj_envs, set True for all four tasks; what RRL's logs
were made with): door, hammer and pen the paper's reward (the same function), relocate 0 with
+10 for the ball within 0.1 m of the target and +20 more within 0.05 m.

Run settings (H-InDex paper / released configs): hammer 100 trajectories x 100 iterations
(2M steps at horizon 200), door 100 x 200 (4M), pen 200 x 400 (8M at horizon 100), relocate
200 x 300; EMA-BN momentum hammer 0.1, door 0, pen 0, relocate 0.01; 25 demos each.
Cameras (the RRL/H-InDex mj_envs fork): door and hammer ``top``, pen ``vil_camera_near``,
relocate ``vil_camera``, ``cam2`` and ``cam3`` (``relocate_dapg.yaml``; features of the three
are concatenated: 3 x 2048 + 24 = 6,168 inputs for ResNets, ``rrl/utils.py`` ~63).

Each task's observation, rewards, goals and failure are functions of an ``AdroitFrame`` (the
state of ``n`` envs after a step, one row each), so the state rollout workers compute them for
a whole lockstep batch at once; ``AdroitEnv.frame()`` gives one env's:
``get_task("door").rewards["v0"](env.frame())[0]``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .spec import CameraSpec, DemoSources, PaperDefaults, SuccessRule, TaskSpec, register_task

HAND_DAPG_URL = (
    "https://raw.githubusercontent.com/aravindr93/hand_dapg/master/dapg/demonstrations/{task}-v0_demos.pickle"
)

# The paper's cameras (H-InDex / RRL mj_envs fork).
DOOR_TOP = CameraSpec("top", pos=(0.0, 0.0, 1.5), euler=(0.0, 0.0, 3.14))
HAMMER_TOP = CameraSpec("top", pos=(0.0, 0.0, 1.1), euler=(0.0, 0.0, 3.14))
PEN_VIL_NEAR = CameraSpec("vil_camera_near", pos=(0.0, -0.8, 0.8), quat=(0.92388, 0.382683, 0.0, 0.0))
RELOCATE_CAM2 = CameraSpec("cam2", pos=(0.0, 0.8, 0.2), euler=(-1.57, 0.0, 3.14))  # the fork's "top"
RELOCATE_CAM3 = CameraSpec("cam3", pos=(0.8, 0.0, 0.2), euler=(0.0, 1.57, 1.57))  # the fork's "left_cross"
RELOCATE_BOTTOM = CameraSpec("bottom", pos=(0.0, -0.04, -1.0), euler=(-3.14, 0.0, 3.14))
"""RRL's first relocate camera (ShahRutav/mj_envs DAPG_relocate.xml): from the floor, looking up
through the fork's invisible table."""


@dataclass(frozen=True)
class AdroitReads:
    """What a task's observation, rewards and goals read from ``MjData`` after a step.

    Each entry maps a key the task's functions use to the gymnasium-robotics attribute that
    holds the id (``grasp_site_id``...) or, for ``sensors``, the sensor's name, so the ids are
    gymnasium-robotics' own. ``AdroitFrame`` holds the values, one row per env."""

    sites: Mapping[str, str] = field(default_factory=dict)
    """key -> attribute with a site id; ``frame.site[key]`` is its ``site_xpos`` (n, 3)."""
    bodies: Mapping[str, str] = field(default_factory=dict)
    """key -> attribute with a body id; ``frame.body[key]`` is its ``xpos`` (n, 3)."""
    quats: Mapping[str, str] = field(default_factory=dict)
    """key -> attribute with a body id; ``frame.quat[key]`` is its ``xquat`` (n, 4)."""
    joints: Mapping[str, str] = field(default_factory=dict)
    """key -> attribute with a qpos address; ``frame.joint[key]`` is that coordinate (n,)."""
    sensors: Mapping[str, str] = field(default_factory=dict)
    """key -> sensor name; ``frame.sensor[key]`` is its (scalar) reading (n,)."""
    constants: tuple[str, ...] = ()
    """Per-env attributes set at reset (pen's lengths); ``frame.const[name]`` (n,)."""


@dataclass
class AdroitFrame:
    """The simulator state of ``n`` Adroit envs after a step, as the task's functions read it.

    Observations, rewards, goals and failures are functions of a frame, computed for a whole
    lockstep batch at once (``hindex_rl.envs.adroit.AdroitEnv.step_batch``) or for one env
    (``n = 1``, ``AdroitEnv.frame``): the same code either way, so a trajectory does not depend
    on the path that stepped it. Where a batch and a single env could round differently, the
    functions compute row by row (``_norms``, ``_squares``)."""

    qpos: np.ndarray
    qvel: np.ndarray
    site: dict[str, np.ndarray]
    body: dict[str, np.ndarray]
    quat: dict[str, np.ndarray]
    joint: dict[str, np.ndarray]
    sensor: dict[str, np.ndarray]
    const: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.qpos)


FrameFn = Callable[[AdroitFrame], np.ndarray]
"""Per-env values of a frame: (n,) rewards or flags, or (n, state_dim) observations."""


@dataclass(frozen=True)
class AdroitSim:
    """What the Adroit builder needs: the gymnasium-robotics class, the hand's qpos slice, and
    the task's observation and gymnasium-robotics' own success flag as functions of a frame."""

    env_class: str
    """``module:Class`` of the gymnasium-robotics environment (imported when an env is made)."""
    gym_id: str
    proprio: slice
    """qpos slice of the 24 hand joints the policy sees as proprioception."""
    reads: AdroitReads
    observe: FrameFn
    """gymnasium-robotics' state observation (its ``_get_obs``, value for value)."""
    gym_success: FrameFn
    """gymnasium-robotics' per-step ``info["success"]``."""
    proprio_options: Mapping[str, slice] = field(default_factory=dict)
    """Other proprioceptions by name (``arm_hand``: CortexBench's, the arm's joints too), as qpos slices."""


def _norms(v: np.ndarray) -> np.ndarray:
    """Each row's Euclidean norm, as ``np.linalg.norm`` of that row computes it (``sqrt(x.dot(x))``:
    a batched sum of squares rounds differently)."""
    return np.sqrt(np.array([row.dot(row) for row in v], np.float64).reshape(len(v)))


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products, as ``np.dot`` of two rows computes them."""
    return np.array([x.dot(y) for x, y in zip(a, b, strict=True)], np.float64).reshape(len(a))


def _squares(x: np.ndarray) -> np.ndarray:
    """``v ** 2`` in Python floats (the C library's pow), as these rewards have always computed it:
    numpy's square differs from it by an ulp on ~0.1% of values, which would move every learning
    curve recorded so far."""
    return np.array([v**2 for v in x.tolist()], np.float64).reshape(len(x))


# --- door ------------------------------------------------------------------------------------

DOOR_READS = AdroitReads(
    sites={"palm": "grasp_site_id", "handle": "handle_site_id"}, joints={"hinge": "door_hinge_addrs"}
)


def door_obs(f: AdroitFrame) -> np.ndarray:
    q, door = f.qpos, f.joint["hinge"]
    palm, handle = f.site["palm"], f.site["handle"]
    is_open = np.where(door > 1.0, 1.0, -1.0)
    return np.concatenate([q[:, 1:-2], q[:, -1:], door[:, None], palm, handle, palm - handle, is_open[:, None]], 1)


def door_reward(f: AdroitFrame) -> np.ndarray:
    d = f.joint["hinge"]
    return -0.1 * _squares(d - 1.57) + 2.0 * (d > 0.2) + 8.0 * (d > 1.0) + 10.0 * (d > 1.35)


def door_reward_v0(f: AdroitFrame) -> np.ndarray:
    """mj_envs v0 dense door reward (the DAPG paper's): reach, open, velocity, bonuses."""
    reach = _norms(f.site["palm"] - f.site["handle"])
    return -0.1 * reach + door_reward(f) - 1e-5 * np.sum(f.qvel**2, axis=1)


def door_goal(f: AdroitFrame) -> np.ndarray:
    return f.joint["hinge"] > 1.4


def door_goal_mj_envs(f: AdroitFrame) -> np.ndarray:
    """The original mj_envs door's goal (the DAPG paper's): hinge >= 1.35 rad, where the +10 starts.

    The RRL / H-InDex fork raised the goal to > 1.4 and left the bonus at > 1.35, so a policy
    can earn the top bonus without meeting the paper's rule; runs report both. It is also
    gymnasium-robotics' own success flag."""
    return f.joint["hinge"] >= 1.35


# --- hammer ----------------------------------------------------------------------------------

HAMMER_READS = AdroitReads(
    sites={"palm": "S_grasp_site_id", "head": "tool_site_id", "nail": "target_obj_site_id", "goal": "goal_site_id"},
    bodies={"hammer": "obj_body_id"},
    quats={"hammer": "obj_body_id"},
    sensors={"nail_impact": "S_nail"},
)


def hammer_obs(f: AdroitFrame) -> np.ndarray:
    from gymnasium_robotics.utils.rotations import quat2euler

    # one row at a time, as gymnasium-robotics converts it: its arctan2s may take numpy's SIMD
    # loops on a batch and round differently from one quaternion's
    rot = np.array([quat2euler(q).ravel() for q in f.quat["hammer"]]).reshape(len(f), 3)
    impact = np.clip(f.sensor["nail_impact"], -1.0, 1.0)
    qv = np.clip(f.qvel, -1.0, 1.0)
    parts = [f.qpos[:, :-6], qv[:, -6:], f.site["palm"], f.body["hammer"], rot, f.site["nail"], impact[:, None]]
    return np.concatenate(parts, 1)


def _nail_depth(f: AdroitFrame) -> np.ndarray:
    return _norms(f.site["nail"] - f.site["goal"])


def hammer_reward(f: AdroitFrame) -> np.ndarray:
    d = _nail_depth(f)
    return -10.0 * d + 25.0 * (d < 0.020) + 75.0 * (d < 0.010)


def hammer_reward_v0(f: AdroitFrame) -> np.ndarray:
    """mj_envs v0 dense hammer reward: reach the handle, head to nail, drive the nail, lift."""
    hammer, head = f.body["hammer"], f.site["head"]
    depth = _nail_depth(f)
    r = -0.1 * _norms(f.site["palm"] - hammer) - _norms(head - f.site["nail"])
    r = r + (-10.0 * depth - 1e-2 * _norms(f.qvel))
    r = r + 2.0 * ((hammer[:, 2] > 0.04) & (head[:, 2] > 0.04))
    return r + 25.0 * (depth < 0.020) + 75.0 * (depth < 0.010)


def hammer_goal(f: AdroitFrame) -> np.ndarray:
    return _nail_depth(f) < 0.010


# --- pen -------------------------------------------------------------------------------------

PEN_READS = AdroitReads(
    sites={
        "goal": "eps_ball_site_id",
        "pen_top": "obj_t_site_id",
        "pen_bottom": "obj_b_site_id",
        "target_top": "tar_t_site_id",
        "target_bottom": "tar_b_site_id",
    },
    bodies={"pen": "obj_body_id"},
    constants=("pen_length", "tar_length"),
)


def _pen_axes(f: AdroitFrame) -> tuple[np.ndarray, np.ndarray]:
    """The pen's and the target's axes over their lengths at reset (gymnasium-robotics' scaling)."""
    pen = (f.site["pen_top"] - f.site["pen_bottom"]) / f.const["pen_length"][:, None]
    target = (f.site["target_top"] - f.site["target_bottom"]) / f.const["tar_length"][:, None]
    return pen, target


def pen_obs(f: AdroitFrame) -> np.ndarray:
    pen, target = _pen_axes(f)
    obj = f.body["pen"]
    parts = [f.qpos[:, :-6], obj, f.qvel[:, -6:], pen, target, obj - f.site["goal"], pen - target]
    return np.concatenate(parts, 1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / _norms(v)[:, None]


def pen_orientation_similarity(f: AdroitFrame) -> np.ndarray:
    pen = _unit(f.site["pen_top"] - f.site["pen_bottom"])
    target = _unit(f.site["target_top"] - f.site["target_bottom"])
    return _dots(pen, target)


def _pen_distance(f: AdroitFrame) -> np.ndarray:
    return _norms(f.body["pen"] - f.site["goal"])


def pen_gym_success(f: AdroitFrame) -> np.ndarray:
    """gymnasium-robotics' flag: near the goal and the length-scaled axes' dot product > 0.95. It is
    also mj_envs' (and so CortexBench's) goal: ``dist < 0.075 and orien_similarity > 0.95``
    (robohive@c1557f5 mj_envs/envs/hand_manipulation_suite/pen_v0.py:86,137-142), the pen's
    ``mj_envs`` rule (the RRL / H-InDex fork dropped the distance)."""
    return (_pen_distance(f) < 0.075) & (_dots(*_pen_axes(f)) > 0.95)


def pen_reward(f: AdroitFrame) -> np.ndarray:
    return np.where((_pen_distance(f) < 0.075) & (pen_orientation_similarity(f) > 0.95), 50.0, 0.0)


def pen_reward_v0(f: AdroitFrame) -> np.ndarray:
    """mj_envs v0 dense pen reward (gymnasium-robotics' dense pen reward is the same)."""
    dist, sim = _pen_distance(f), pen_orientation_similarity(f)
    r = -dist + sim + 10.0 * ((dist < 0.075) & (sim > 0.9)) + 50.0 * ((dist < 0.075) & (sim > 0.95))
    return r - 5.0 * pen_fell(f)


def pen_goal(f: AdroitFrame) -> np.ndarray:
    return pen_orientation_similarity(f) > 0.95


def pen_fell(f: AdroitFrame) -> np.ndarray:
    return f.body["pen"][:, 2] < 0.075


# --- relocate --------------------------------------------------------------------------------

RELOCATE_READS = AdroitReads(
    sites={"palm": "S_grasp_site_id", "target": "target_obj_site_id"}, bodies={"ball": "obj_body_id"}
)


def relocate_obs(f: AdroitFrame) -> np.ndarray:
    ball, palm, target = f.body["ball"], f.site["palm"], f.site["target"]
    return np.concatenate([f.qpos[:, :-6], palm - ball, palm - target, ball - target], 1)


def relocate_reward(f: AdroitFrame) -> np.ndarray:
    """mj_envs v0 dense reward (the reach term with its original, negative sign)."""
    ball, palm, target = f.body["ball"], f.site["palm"], f.site["target"]
    r = -0.1 * _norms(palm - ball)
    carried = r + (1.0 - 0.5 * _norms(palm - target) - 0.5 * _norms(ball - target))
    r = np.where(ball[:, 2] > 0.04, carried, r)
    d = _norms(ball - target)
    return r + 10.0 * (d < 0.1) + 20.0 * (d < 0.05)


def relocate_reward_sparse(f: AdroitFrame) -> np.ndarray:
    """The RRL fork's sparse relocate reward: 0, +10 with the ball within 0.1 m of the target,
    +20 more within 0.05 m (ShahRutav/mj_envs relocate_v0.py, USE_SPARSE_REWARDS)."""
    d = _norms(f.body["ball"] - f.site["target"])
    return 10.0 * (d < 0.1) + 20.0 * (d < 0.05)


def relocate_goal(f: AdroitFrame) -> np.ndarray:
    return _norms(f.body["ball"] - f.site["target"]) < 0.1


# --- the fork's looks (``visuals="fork"``) -------------------------------------------------------


def _unchanged_visuals(model: Any) -> None:
    """Door and hammer: the fork's models look as gymnasium-robotics' do."""


def pen_fork_visuals(model: Any) -> None:
    """The RRL / H-InDex fork's pen: the pen and its target opaque (H-InDex
    stage3_RL/mj_envs/.../DAPG_pen.xml:70-71,85-86: rgba .6 .6 .6 1), where gymnasium-robotics
    draws them translucent (alpha .6 / .3)."""
    for name in ("pen", "target"):
        model.geom(name).rgba[3] = 1.0


def relocate_fork_visuals(model: Any) -> None:
    """RRL's fork relocate (ShahRutav/mj_envs DAPG_relocate.xml:23,35-39,64,75): the table and its
    legs invisible (rgba 0 0 0 0, still colliding), a red ball (rgba 1 0 0 1, no material), the
    target at alpha 0.3, and a light that casts no shadow."""
    for geom in model.body("table").geoms:
        geom.rgba = [0.0, 0.0, 0.0, 0.0]
    ball = model.geom("sphere")
    ball.material = ""
    ball.rgba = [1.0, 0.0, 0.0, 1.0]
    model.site("target").rgba = [0.0, 1.0, 0.0, 0.3]
    for light in model.lights:
        light.castshadow = False


def _adroit(
    name: str,
    env_class: str,
    *,
    horizon: int,
    cameras: tuple[str, ...],
    extra_cameras: tuple[CameraSpec, ...],
    proprio: slice,
    state_dim: int,
    act_dim: int,
    goal: Any,
    goal_text: str,
    min_steps: int,
    paper: Any,
    v0: Any,
    defaults: PaperDefaults,
    init_keys: tuple[str, ...],
    reads: AdroitReads,
    observe: FrameFn,
    gym_success: FrameFn,
    fell: Any = None,
    alt_goals: Any = None,
    sparse: Any = None,
    fork_visuals: Callable[[Any], None] = _unchanged_visuals,
    proprio_options: Mapping[str, tuple[slice, int]] | None = None,
) -> TaskSpec:
    return register_task(
        TaskSpec(
            name=name,
            suite="adroit",
            builder="hindex_rl.envs.adroit:AdroitEnv",
            horizon=horizon,
            cameras=cameras,
            proprio_dim=24,
            state_dim=state_dim,
            act_dim=act_dim,
            goal=goal,
            success=SuccessRule(goal_text, min_steps),
            rewards={"paper": paper, "v0": v0, "dense": None, "sparse": paper if sparse is None else sparse},
            defaults=defaults,
            demos=DemoSources(
                init_keys=init_keys,
                human_url=HAND_DAPG_URL.format(task=name),
                files={
                    "human": (f"{name}_demos.npz", f"{name}-v0_demos.pickle"),
                    "expert": (f"{name}_expert_demos.npz",),
                },
                expert_policy=(f"adroit-experts/{name}_expert.npz", f"{name}_expert.npz"),
            ),
            fell=fell,
            alt_goals=alt_goals or {},
            visuals={"fork": fork_visuals},
            extra_cameras=extra_cameras,
            proprio_options={k: width for k, (_, width) in (proprio_options or {}).items()},
            sim=AdroitSim(
                env_class,
                f"AdroitHand{name.capitalize()}-v1",
                proprio,
                reads,
                observe,
                gym_success,
                {k: sl for k, (sl, _) in (proprio_options or {}).items()},
            ),
        )
    )


_GR = "gymnasium_robotics.envs.adroit_hand"

DOOR = _adroit(
    "door",
    f"{_GR}.adroit_door:AdroitHandDoorEnv",
    horizon=200,
    cameras=("top",),
    extra_cameras=(DOOR_TOP,),
    proprio=slice(4, -2),
    state_dim=39,
    act_dim=28,
    goal=door_goal,
    goal_text="door hinge > 1.4 rad",
    min_steps=25,
    paper=door_reward,
    v0=door_reward_v0,
    defaults=PaperDefaults(trajectories=100, iterations=200, ema_momentum=0.0),
    reads=DOOR_READS,
    observe=door_obs,
    gym_success=door_goal_mj_envs,
    init_keys=("door_body_pos", "qpos", "qvel"),
    alt_goals={"mj_envs": ("door hinge >= 1.35 rad (original mj_envs)", door_goal_mj_envs)},
)
HAMMER = _adroit(
    "hammer",
    f"{_GR}.adroit_hammer:AdroitHandHammerEnv",
    horizon=200,
    cameras=("top",),
    extra_cameras=(HAMMER_TOP,),
    proprio=slice(2, -7),
    state_dim=46,
    act_dim=26,
    goal=hammer_goal,
    goal_text="nail within 0.01 m of the goal",
    min_steps=25,
    paper=hammer_reward,
    v0=hammer_reward_v0,
    defaults=PaperDefaults(trajectories=100, iterations=100, ema_momentum=0.1),
    reads=HAMMER_READS,
    observe=hammer_obs,
    gym_success=hammer_goal,
    init_keys=("board_pos", "qpos", "qvel"),
)
PEN = _adroit(
    "pen",
    f"{_GR}.adroit_pen:AdroitHandPenEnv",
    horizon=100,
    cameras=("vil_camera_near",),
    extra_cameras=(PEN_VIL_NEAR,),
    proprio=slice(None, -6),
    state_dim=45,
    act_dim=24,
    goal=pen_goal,
    goal_text="pen orientation similarity > 0.95",
    min_steps=20,
    paper=pen_reward,
    v0=pen_reward_v0,
    defaults=PaperDefaults(trajectories=200, iterations=400, ema_momentum=0.0),
    reads=PEN_READS,
    observe=pen_obs,
    gym_success=pen_gym_success,
    init_keys=("desired_orien", "qpos", "qvel"),
    fell=pen_fell,
    fork_visuals=pen_fork_visuals,
    proprio_options={"arm_hand": (slice(None, -6), 24)},  # CortexBench: get_obs()[:24], the same 24 joints
    alt_goals={
        "mj_envs": (
            "pen within 0.075 m of the goal and length-scaled axes' dot product > 0.95 (original mj_envs, CortexBench)",
            pen_gym_success,
        )
    },
)
RELOCATE = _adroit(
    "relocate",
    f"{_GR}.adroit_relocate:AdroitHandRelocateEnv",
    horizon=200,
    cameras=("vil_camera", "cam2", "cam3"),  # relocate_dapg.yaml; features concatenated in this order
    extra_cameras=(RELOCATE_CAM2, RELOCATE_CAM3, RELOCATE_BOTTOM),
    proprio=slice(6, -6),
    state_dim=39,
    act_dim=30,
    goal=relocate_goal,
    goal_text="ball within 0.1 m of the target",
    min_steps=25,
    paper=relocate_reward,
    v0=relocate_reward,
    sparse=relocate_reward_sparse,
    fork_visuals=relocate_fork_visuals,
    proprio_options={"arm_hand": (slice(None, -6), 30)},  # CortexBench: get_obs()[:30] = qpos[:30], arm and hand
    defaults=PaperDefaults(trajectories=200, iterations=300, ema_momentum=0.01),
    reads=RELOCATE_READS,
    observe=relocate_obs,
    gym_success=relocate_goal,
    init_keys=("obj_pos", "target_pos", "qpos", "qvel"),
)
