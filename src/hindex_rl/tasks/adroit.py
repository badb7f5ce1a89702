"""The four Adroit tasks exactly as the paper used them: horizons, cameras, proprioception,
rewards, success rules and per-task run settings, one registry row each.

Rewards: the paper's runs used the RRL fork's "sparse" rewards for door, hammer and pen and
the dense reward for relocate; episode returns are only comparable under the same reward.
The door reward of the fork (and so the paper's) is hinge-only: it has no reach term.
Relocate's paper reward is mj_envs v0's dense reward: gymnasium-robotics 1.4.2's v1 flips
the sign of its 0.1 * ||palm - object|| reach term (fixed upstream only in v2). ``v0`` is
mj_envs v0's dense reward for every task (the DAPG paper's), with the reach terms' sign as
v0 had it; ``dense`` is gymnasium-robotics' own.

Run settings (H-InDex paper / released configs): hammer 100 trajectories x 100 iterations
(2M steps at horizon 200), door 100 x 200 (4M), pen 200 x 400 (8M at horizon 100), relocate
200 x 300; EMA-BN momentum hammer 0.1, door 0, pen 0, relocate 0.01; 25 demos each.
Cameras (the RRL/H-InDex mj_envs fork): door and hammer ``top``, pen ``vil_camera_near``,
relocate ``vil_camera``, ``cam2`` and ``cam3`` (``relocate_dapg.yaml``; features of the three
are concatenated: 3 x 2048 + 24 = 6,168 inputs for ResNets, ``rrl/utils.py`` ~63).
"""

from __future__ import annotations

from dataclasses import dataclass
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
RELOCATE_CAM2 = CameraSpec("cam2", pos=(0.0, 0.8, 0.2), euler=(-1.57, 0.0, 3.14))
RELOCATE_CAM3 = CameraSpec("cam3", pos=(0.8, 0.0, 0.2), euler=(0.0, 1.57, 1.57))


@dataclass(frozen=True)
class AdroitSim:
    """What the Adroit builder needs: the gymnasium-robotics class and the hand's qpos slice."""

    env_class: str
    """``module:Class`` of the gymnasium-robotics environment (imported when an env is made)."""
    gym_id: str
    proprio: slice
    """qpos slice of the 24 hand joints the policy sees as proprioception."""


# --- door ------------------------------------------------------------------------------------


def _door_pos(env) -> float:
    return float(env.data.qpos[env.door_hinge_addrs])


def door_reward(env) -> float:
    d = _door_pos(env)
    return -0.1 * (d - 1.57) ** 2 + 2.0 * (d > 0.2) + 8.0 * (d > 1.0) + 10.0 * (d > 1.35)


def door_reward_v0(env) -> float:
    """mj_envs v0 dense door reward (the DAPG paper's): reach, open, velocity, bonuses."""
    palm = env.data.site_xpos[env.grasp_site_id]
    handle = env.data.site_xpos[env.handle_site_id]
    return -0.1 * float(np.linalg.norm(palm - handle)) + door_reward(env) - 1e-5 * float(np.sum(env.data.qvel**2))


def door_goal(env) -> bool:
    return _door_pos(env) > 1.4


def door_goal_mj_envs(env) -> bool:
    """The original mj_envs door's goal (the DAPG paper's): hinge >= 1.35 rad, where the +10 starts.

    The RRL / H-InDex fork raised the goal to > 1.4 and left the bonus at > 1.35, so a policy
    can earn the top bonus without meeting the paper's rule; runs report both."""
    return _door_pos(env) >= 1.35


# --- hammer ----------------------------------------------------------------------------------


def _nail_depth(env) -> float:
    nail = env.data.site_xpos[env.target_obj_site_id]
    goal = env.data.site_xpos[env.goal_site_id]
    return float(np.linalg.norm(nail - goal))


def hammer_reward(env) -> float:
    d = _nail_depth(env)
    return -10.0 * d + 25.0 * (d < 0.020) + 75.0 * (d < 0.010)


def hammer_reward_v0(env) -> float:
    """mj_envs v0 dense hammer reward: reach the handle, head to nail, drive the nail, lift."""
    d = env.data
    hammer = d.xpos[env.obj_body_id]
    palm = d.site_xpos[env.S_grasp_site_id]
    head = d.site_xpos[env.tool_site_id]
    nail = d.site_xpos[env.target_obj_site_id]
    depth = _nail_depth(env)
    r = -0.1 * float(np.linalg.norm(palm - hammer)) - float(np.linalg.norm(head - nail))
    r += -10.0 * depth - 1e-2 * float(np.linalg.norm(d.qvel))
    r += 2.0 * (hammer[2] > 0.04 and head[2] > 0.04)
    return r + 25.0 * (depth < 0.020) + 75.0 * (depth < 0.010)


def hammer_goal(env) -> bool:
    return _nail_depth(env) < 0.010


# --- pen -------------------------------------------------------------------------------------


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def pen_orientation_similarity(env) -> float:
    sx = env.data.site_xpos
    pen = _unit(sx[env.obj_t_site_id] - sx[env.obj_b_site_id])
    target = _unit(sx[env.tar_t_site_id] - sx[env.tar_b_site_id])
    return float(pen @ target)


def _pen_distance(env) -> float:
    return float(np.linalg.norm(env.data.xpos[env.obj_body_id] - env.data.site_xpos[env.eps_ball_site_id]))


def pen_reward(env) -> float:
    return 50.0 if (_pen_distance(env) < 0.075 and pen_orientation_similarity(env) > 0.95) else 0.0


def pen_reward_v0(env) -> float:
    """mj_envs v0 dense pen reward (gymnasium-robotics' dense pen reward is the same)."""
    dist, sim = _pen_distance(env), pen_orientation_similarity(env)
    r = -dist + sim + 10.0 * (dist < 0.075 and sim > 0.9) + 50.0 * (dist < 0.075 and sim > 0.95)
    return r - 5.0 * pen_fell(env)


def pen_goal(env) -> bool:
    return pen_orientation_similarity(env) > 0.95


def pen_fell(env) -> bool:
    return float(env.data.xpos[env.obj_body_id][2]) < 0.075


# --- relocate --------------------------------------------------------------------------------


def _relocate_positions(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    obj = env.data.xpos[env.obj_body_id]
    palm = env.data.site_xpos[env.S_grasp_site_id]
    target = env.data.site_xpos[env.target_obj_site_id]
    return obj, palm, target


def relocate_reward(env) -> float:
    """mj_envs v0 dense reward (the reach term with its original, negative sign)."""
    obj, palm, target = _relocate_positions(env)
    r = -0.1 * float(np.linalg.norm(palm - obj))
    if obj[2] > 0.04:
        r += 1.0 - 0.5 * float(np.linalg.norm(palm - target)) - 0.5 * float(np.linalg.norm(obj - target))
    d = float(np.linalg.norm(obj - target))
    return r + 10.0 * (d < 0.1) + 20.0 * (d < 0.05)


def relocate_goal(env) -> bool:
    obj, _, target = _relocate_positions(env)
    return float(np.linalg.norm(obj - target)) < 0.1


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
    fell: Any = None,
    alt_goals: Any = None,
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
            rewards={"paper": paper, "v0": v0, "dense": None},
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
            extra_cameras=extra_cameras,
            sim=AdroitSim(env_class, f"AdroitHand{name.capitalize()}-v1", proprio),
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
    init_keys=("desired_orien", "qpos", "qvel"),
    fell=pen_fell,
)
RELOCATE = _adroit(
    "relocate",
    f"{_GR}.adroit_relocate:AdroitHandRelocateEnv",
    horizon=200,
    cameras=("vil_camera", "cam2", "cam3"),  # relocate_dapg.yaml; features concatenated in this order
    extra_cameras=(RELOCATE_CAM2, RELOCATE_CAM3),
    proprio=slice(6, -6),
    state_dim=39,
    act_dim=30,
    goal=relocate_goal,
    goal_text="ball within 0.1 m of the target",
    min_steps=25,
    paper=relocate_reward,
    v0=relocate_reward,
    defaults=PaperDefaults(trajectories=200, iterations=300, ema_momentum=0.01),
    init_keys=("obj_pos", "target_pos", "qpos", "qvel"),
)
