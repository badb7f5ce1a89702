"""The four Adroit tasks exactly as the paper used them: horizons, cameras, proprioception,
rewards and success rules, in one table.

Rewards: the paper's runs used the RRL fork's "sparse" rewards for door, hammer and pen and
the dense reward for relocate; episode returns are only comparable under the same reward.
Relocate's paper reward is mj_envs v0's dense reward: gymnasium-robotics 1.4.2's v1 flips
the sign of its 0.1 * ||palm - object|| reach term (fixed upstream only in v2). ``v0_reward``
is mj_envs v0's dense reward for every task (the DAPG paper's), with the reach terms' sign
as v0 had it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from gymnasium_robotics.envs.adroit_hand.adroit_door import AdroitHandDoorEnv
from gymnasium_robotics.envs.adroit_hand.adroit_hammer import AdroitHandHammerEnv
from gymnasium_robotics.envs.adroit_hand.adroit_pen import AdroitHandPenEnv
from gymnasium_robotics.envs.adroit_hand.adroit_relocate import AdroitHandRelocateEnv

from .cameras import DOOR_TOP, HAMMER_TOP, PEN_VIL_NEAR, RELOCATE_CAM2, RELOCATE_CAM3, CameraSpec

StateFn = Callable[[object], float]


@dataclass(frozen=True)
class TaskSpec:
    """One Adroit task's settings (paper values; sources in the module docstring)."""

    name: str
    base_env: type
    """gymnasium-robotics environment class the task builds on."""
    gym_id: str
    horizon: int
    default_camera: str
    cameras: tuple[CameraSpec, ...]
    """Cameras added to the model (beyond gymnasium-robotics' fixed and vil_camera)."""
    proprio: slice
    """qpos slice of the 24 hand joints the policy sees as proprioception."""
    success_min_steps: int
    """An episode succeeds when the goal holds on more than this many steps."""
    state_dim: int
    act_dim: int
    goal: Callable[[object], bool]
    paper_reward: StateFn
    """H-InDex / RRL reward (sparse for door, hammer, pen; dense for relocate)."""
    v0_reward: StateFn
    """mj_envs v0 dense reward, as the DAPG paper trained with."""
    fell: Callable[[object], bool] | None = None
    """Episode-ending failure (pen dropped), or None."""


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


TASKS: dict[str, TaskSpec] = {
    "door": TaskSpec(
        "door",
        AdroitHandDoorEnv,
        "AdroitHandDoor-v1",
        horizon=200,
        default_camera="top",
        cameras=(DOOR_TOP,),
        proprio=slice(4, -2),
        success_min_steps=25,
        state_dim=39,
        act_dim=28,
        goal=door_goal,
        paper_reward=door_reward,
        v0_reward=door_reward_v0,
    ),
    "hammer": TaskSpec(
        "hammer",
        AdroitHandHammerEnv,
        "AdroitHandHammer-v1",
        horizon=200,
        default_camera="top",
        cameras=(HAMMER_TOP,),
        proprio=slice(2, -7),
        success_min_steps=25,
        state_dim=46,
        act_dim=26,
        goal=hammer_goal,
        paper_reward=hammer_reward,
        v0_reward=hammer_reward_v0,
    ),
    "pen": TaskSpec(
        "pen",
        AdroitHandPenEnv,
        "AdroitHandPen-v1",
        horizon=100,
        default_camera="vil_camera_near",
        cameras=(PEN_VIL_NEAR,),
        proprio=slice(None, -6),
        success_min_steps=20,
        state_dim=45,
        act_dim=24,
        goal=pen_goal,
        paper_reward=pen_reward,
        v0_reward=pen_reward_v0,
        fell=pen_fell,
    ),
    "relocate": TaskSpec(
        "relocate",
        AdroitHandRelocateEnv,
        "AdroitHandRelocate-v1",
        horizon=200,
        default_camera="vil_camera",
        cameras=(RELOCATE_CAM2, RELOCATE_CAM3),
        proprio=slice(6, -6),
        success_min_steps=25,
        state_dim=39,
        act_dim=30,
        goal=relocate_goal,
        paper_reward=relocate_reward,
        v0_reward=relocate_reward,
    ),
}


def get_task(name: str) -> TaskSpec:
    """The spec of an Adroit task; unknown names raise with the valid list."""
    try:
        return TASKS[name]
    except KeyError:
        import difflib

        close = difflib.get_close_matches(str(name), list(TASKS), n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"unknown task {name!r}.{hint} Valid tasks: {', '.join(TASKS)}.") from None


def episode_success(goal_steps: int, spec: TaskSpec) -> bool:
    """The paper's episode-level success rule: goal held on more than N steps."""
    return goal_steps > spec.success_min_steps
