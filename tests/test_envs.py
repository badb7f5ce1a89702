"""Adroit tasks: construction, cameras, observations, rewards, success, determinism, workers."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hindex_repr.errors import ConfigError
from hindex_rl.envs import camera_key, make, make_vector
from hindex_rl.tasks import CameraSpec, get_task, list_tasks

TASKS = list_tasks("adroit")

DIMS = {"door": (39, 28), "hammer": (46, 26), "pen": (45, 24), "relocate": (39, 30)}
HAND_JOINT_PREFIXES = ("WRJ", "FFJ", "MFJ", "RFJ", "LFJ", "THJ")


@pytest.mark.parametrize("task", list(TASKS))
def test_state_mode_and_proprio(task) -> None:
    env = make(task, obs="state")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (DIMS[task][0],) and env.action_space.shape == (DIMS[task][1],)
    # independent: the 24 hand joints found by name
    m = env.model
    hand = [m.jnt_qposadr[j] for j in range(m.njnt) if m.joint(j).name.startswith(HAND_JOINT_PREFIXES)]
    assert len(hand) == 24
    np.testing.assert_array_equal(env.proprio, env.data.qpos[hand].astype(np.float32))
    assert env.proprio.dtype == np.float32
    env.close()


@pytest.mark.parametrize("task", list(TASKS))
def test_pixel_mode_observation(task, rendering) -> None:
    env = make(task, width=96, height=80)
    obs, _ = env.reset(seed=1)
    assert obs["pixels"].shape == (80, 96, 3) and obs["pixels"].dtype == np.uint8
    assert obs["proprio"].shape == (24,) and obs["state"].shape == (DIMS[task][0],)
    assert env.observation_space.contains(obs)
    assert obs["pixels"].std() > 10  # not blank
    qpos = env.data.qpos.copy()
    qpos[env.task_spec.sim.proprio] += 0.4  # bend every hand joint
    env.sim.set_state(qpos, env.data.qvel)
    moved = env.render()
    assert np.abs(moved.astype(int) - obs["pixels"]).mean() > 0.5
    assert env.config()["render"]["cameras"] == list(env.task_spec.cameras)
    env.close()


def _cam(env, name):
    m = env.model
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
    assert i >= 0, name
    return m.cam_pos[i], m.cam_quat[i], m.cam_fovy[i], m.cam_bodyid[i]


@pytest.mark.parametrize(
    ("task", "name", "pos"),
    [
        ("door", "top", (0, 0, 1.5)),
        ("hammer", "top", (0, 0, 1.1)),
        ("pen", "vil_camera_near", (0, -0.8, 0.8)),
        ("relocate", "cam2", (0, 0.8, 0.2)),
        ("relocate", "cam3", (0.8, 0, 0.2)),
        ("relocate", "vil_camera", (0, -1.2, 1.2)),
    ],
)
def test_paper_cameras(task, name, pos) -> None:
    env = make(task, obs="state")
    p, q, fovy, body = _cam(env, name)
    np.testing.assert_allclose(p, pos, atol=1e-12)
    assert fovy == 45 and body == 0  # fixed on the world body
    if name == "vil_camera_near":
        np.testing.assert_allclose(
            q, np.array([0.92388, 0.382683, 0, 0]) / np.linalg.norm([0.92388, 0.382683]), atol=1e-6
        )
    env.close()


def test_euler_conversion_matches_the_xml_compiler() -> None:
    """pen's XML has view_2 at euler (-1.57, 0, 3.14); our conversion must give its quat."""
    env = make("pen", obs="state", extra_cameras=(CameraSpec("mine", (0, 0.5, 0.2), euler=(-1.57, 0, 3.14)),))
    _, q_xml, _, _ = _cam(env, "view_2")
    _, q_ours, _, _ = _cam(env, "mine")
    np.testing.assert_allclose(q_ours, q_xml, atol=1e-12)
    _, q_top, _, _ = _cam(make("door", obs="state"), "top")
    np.testing.assert_allclose(q_top, [np.cos(1.57), 0, 0, np.sin(1.57)], atol=1e-9)


def _set_joint(env, name, value) -> None:
    qpos = env.data.qpos.copy()
    qpos[env.model.jnt_qposadr[env.model.joint(name).id]] = value
    env.sim.set_state(qpos, np.zeros_like(env.data.qvel))


def test_door_paper_reward_and_goal() -> None:
    env = make("door", obs="state")
    env.reset(seed=0)
    spec = get_task("door")
    _set_joint(env, "door_hinge", 1.5)
    assert spec.rewards["paper"](env.frame())[0] == pytest.approx(-0.1 * 0.07**2 + 20)
    assert spec.goal(env.frame())[0]
    _set_joint(env, "door_hinge", 1.38)  # past the 1.35 bonus, short of the 1.4 goal
    assert spec.rewards["paper"](env.frame())[0] == pytest.approx(-0.1 * 0.19**2 + 20)
    assert not spec.goal(env.frame())[0]
    _set_joint(env, "door_hinge", 0.5)
    assert spec.rewards["paper"](env.frame())[0] == pytest.approx(-0.1 * 1.07**2 + 2)


def test_hammer_paper_reward_follows_nail_depth() -> None:
    env = make("hammer", obs="state")
    env.reset(seed=0)
    d = float(np.linalg.norm(env.data.site("S_target").xpos - env.data.site("nail_goal").xpos))
    assert d > 0.02
    assert get_task("hammer").rewards["paper"](env.frame())[0] == pytest.approx(-10 * d)
    assert not get_task("hammer").goal(env.frame())[0]


def test_pen_reward_when_aligned_and_fall_ends_episode() -> None:
    env = make("pen", obs="state")
    env.reset(seed=0)
    spec = get_task("pen")
    sim0 = spec.goal.__globals__["pen_orientation_similarity"](env.frame())[0]
    # turn the target to the pen's current orientation: axes align, similarity -> 1
    env.model.body_quat[env.model.body("target").id] = env.data.body("Object").xquat
    mujoco.mj_forward(env.model, env.data)
    sim = spec.goal.__globals__["pen_orientation_similarity"](env.frame())[0]
    assert sim > 0.999 and spec.goal(env.frame())[0] and sim0 < 0.95
    dist = float(np.linalg.norm(env.data.body("Object").xpos - env.data.site("eps_ball").xpos))
    assert spec.rewards["paper"](env.frame())[0] == (50.0 if dist < 0.075 else 0.0)
    # drop the pen below z = 0.075 along whichever slide joint points (most) along world z
    slides = [env.model.joint(n).id for n in ("OBJTx", "OBJTy", "OBJTz")]
    j = max(slides, key=lambda i: abs(env.data.xaxis[i][2]))
    _set_joint(env, env.model.joint(j).name, -0.2 / env.data.xaxis[j][2])
    assert env.data.body("Object").xpos[2] < 0.075
    _, _, terminated, truncated, _ = env.step(np.zeros(24))
    assert terminated and not truncated


def test_relocate_goal_at_target() -> None:
    env = make("relocate", obs="state")
    env.reset(seed=0)
    target = env.data.site("target").xpos.copy()
    obj0 = env.data.body("Object").xpos.copy()
    qpos = env.data.qpos.copy()
    for axis, n in enumerate(("OBJTx", "OBJTy", "OBJTz")):
        qpos[env.model.jnt_qposadr[env.model.joint(n).id]] += target[axis] - obj0[axis]
    env.sim.set_state(qpos, np.zeros_like(env.data.qvel))
    spec = get_task("relocate")
    assert spec.goal(env.frame())[0]
    palm = env.data.site("S_grasp").xpos
    obj = env.data.body("Object").xpos
    lifted = obj[2] > 0.04
    expected = -0.1 * np.linalg.norm(palm - obj) + 30.0
    if lifted:
        expected += 1.0 - 0.5 * np.linalg.norm(palm - target) - 0.5 * np.linalg.norm(obj - target)
    assert spec.rewards["paper"](env.frame())[0] == pytest.approx(expected, abs=1e-6)


def test_horizon_truncates_and_seeded_reset_is_deterministic(rendering) -> None:
    a, b = make("door", width=64, height=64), make("door", width=64, height=64)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    np.testing.assert_array_equal(oa["state"], ob["state"])
    np.testing.assert_array_equal(oa["pixels"], ob["pixels"])
    c = make("door", obs="state", max_episode_steps=3)
    c.reset(seed=0)
    flags = [c.step(np.zeros(28))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_vector_env_matches_serial_envs(rendering) -> None:
    vec = make_vector("hammer", 2, width=48, height=48)
    try:
        obs, _ = vec.reset(seed=[3, 4])
        serial = [make("hammer", width=48, height=48) for _ in range(2)]
        for i, (env, seed) in enumerate(zip(serial, (3, 4), strict=True)):
            o, _ = env.reset(seed=seed)
            np.testing.assert_array_equal(obs["pixels"][i], o["pixels"])
        acts = np.stack([np.linspace(-0.5, 0.5, 26), np.linspace(0.5, -0.5, 26)]).astype(np.float32)
        obs, *_ = vec.step(acts)
        for i, env in enumerate(serial):
            o, *_ = env.step(acts[i])
            np.testing.assert_array_equal(obs["pixels"][i], o["pixels"])
            np.testing.assert_array_equal(obs["state"][i], o["state"])
    finally:
        vec.close()


def test_bad_names_give_clear_errors() -> None:
    with pytest.raises(ValueError, match="Did you mean 'hammer'"):
        make("hamer")
    with pytest.raises(ValueError, match="cameras"):
        make("door", camera="nope")
    with pytest.raises(ValueError, match="obs must be"):
        make("door", obs="rgb")
    with pytest.raises(ValueError, match="fork"):
        make_vector("door", 2, context="fork")


@pytest.mark.parametrize(
    ("task", "reach"),
    [
        ("door", ("S_grasp", "site", "S_handle", "site")),
        ("hammer", ("S_grasp", "site", "Object", "body")),
        ("relocate", ("S_grasp", "site", "Object", "body")),
        ("pen", None),
    ],
)
def test_v0_reward_is_v1_dense_with_the_reach_sign_restored(task, reach) -> None:
    """gymnasium-robotics 1.4.2 adds +0.1 * reach where mj_envs v0 subtracted it."""
    env = make(task, obs="state", reward="v0")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        _, dense, _, _, _ = env.sim.step(rng.uniform(-1, 1, env.action_space.shape))
        v0 = env.task_spec.rewards["v0"](env.frame())[0]
        if reach is None:
            assert v0 == pytest.approx(dense)
        else:
            a = getattr(env.data, reach[1])(reach[0]).xpos
            b = getattr(env.data, reach[3])(reach[2]).xpos
            assert v0 - dense == pytest.approx(-0.2 * np.linalg.norm(a - b), abs=1e-9)


def test_several_cameras_render_different_frames(rendering) -> None:
    """relocate's three release cameras: one observation key each, three different images."""
    cams = ("vil_camera", "cam2", "cam3")
    env = make("relocate", cameras=cams, width=48, height=48)
    obs, _ = env.reset(seed=0)
    keys = [camera_key(i, c) for i, c in enumerate(cams)]
    assert keys == ["pixels", "pixels/cam2", "pixels/cam3"]
    assert env.observation_space.contains(obs)
    frames = [obs[k].astype(int) for k in keys]
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.abs(frames[i] - frames[j]).mean() > 5
    assert env.config()["render"]["cameras"] == list(cams)
    env.close()


def test_unseen_backgrounds_change_the_scene_not_the_task(rendering) -> None:
    frames = {}
    for b in (None, 0, 0, 1):
        env = make("door", width=64, height=64, background=b)
        obs, _ = env.reset(seed=3)
        if b in frames:
            np.testing.assert_array_equal(obs["pixels"], frames[b][0])  # seeded: the same scene again
        frames[b] = (obs["pixels"], obs["state"])
        assert env.config()["background"] == b
        env.close()
    assert np.abs(frames[0][0].astype(int) - frames[None][0]).mean() > 10
    assert np.abs(frames[1][0].astype(int) - frames[0][0]).mean() > 10
    np.testing.assert_array_equal(frames[0][1], frames[None][1])  # physics and state untouched


@pytest.mark.parametrize("task", ["door", "hammer", "pen", "relocate"])
def test_adroit_step_is_gymnasium_robotics_own(task) -> None:
    """The library steps Adroit itself (``AdroitEnv.step_batch``): its state observation and
    success flag must be the ones gymnasium-robotics' own ``step`` returns, value for value."""
    ours, ref = make(task, obs="state", reward="v0"), make(task, obs="state", reward="dense")
    o1, _ = ours.reset(seed=3)
    o2, _ = ref.sim.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(1)
    for _ in range(40):
        a = rng.uniform(-1.2, 1.2, ours.action_space.shape).astype(np.float32)  # beyond [-1, 1]: clipped alike
        o1, _, _, _, info = ours.step(a)
        o2, _, _, _, gym_info = ref.sim.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert info["success"] == bool(gym_info["success"])


def test_adroit_step_batch_is_each_envs_own_step() -> None:
    """One batched step of three hammer envs (its observation converts quaternions) gives what
    stepping each alone gives, to the bit; a wrong action shape says what was expected."""
    batch = [make("hammer", obs="state", reward="v0", max_episode_steps=6) for _ in range(3)]
    alone = [make("hammer", obs="state", reward="v0", max_episode_steps=6) for _ in range(3)]
    for i, (b, a) in enumerate(zip(batch, alone, strict=True)):
        b.reset(seed=i)
        a.reset(seed=i)
    rng = np.random.default_rng(0)
    for _ in range(6):
        acts = rng.uniform(-1, 1, (3, 26)).astype(np.float32)
        together = type(batch[0]).step_batch(batch, acts)
        for (o, r, te, tr, info), env, act in zip(together, alone, acts, strict=True):
            o2, r2, te2, tr2, info2 = env.step(act)
            np.testing.assert_array_equal(o, o2)
            assert (r, te, tr, info) == (r2, te2, tr2, info2)
    assert together[0][3] and together[0][4]["goal_steps"] == alone[0]._goal_steps
    # without the contact forces (the rollout workers' step) the trajectory is the same: the
    # physics state the next step starts from, and everything the step returns
    lean = [make("hammer", obs="state", reward="v0", max_episode_steps=6) for _ in range(3)]
    for i, (b, a) in enumerate(zip(lean, alone, strict=True)):
        b.reset(seed=i)
        a.reset(seed=i)
    for _ in range(6):
        acts = rng.uniform(-1, 1, (3, 26)).astype(np.float32)
        skipped = type(lean[0]).step_batch(lean, acts, contact_forces=False)
        full = type(alone[0]).step_batch(alone, acts)
        for (o, r, te, tr, info), (o2, r2, te2, tr2, info2) in zip(skipped, full, strict=True):
            np.testing.assert_array_equal(o, o2)
            assert (r, te, tr, info) == (r2, te2, tr2, info2)
        for b, a in zip(lean, alone, strict=True):
            for name in ("qpos", "qvel", "act", "qacc_warmstart", "sensordata"):
                np.testing.assert_array_equal(getattr(b.data, name), getattr(a.data, name))
    assert not np.array_equal(lean[0].data.cfrc_ext, alone[0].data.cfrc_ext)  # what it skipped
    with pytest.raises(ConfigError, match=r"expected \(3, 26\)"):
        type(batch[0]).step_batch(batch, np.zeros((3, 24)))
