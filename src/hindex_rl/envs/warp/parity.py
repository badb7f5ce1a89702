"""MuJoCo Warp against MuJoCo C, measured: what a ``--sim warp`` run records and the parity table shows.

Three comparisons per task, each with a verdict:

- **replay**: the simulation check's action sequence (``simcheck.reference_actions``: a smooth
  AR(1) walk, ``simcheck.STEPS`` steps from reset seed ``simcheck.SEED``) stepped on a CPU env and
  on a Warp world from the same reset; the largest |Δ state observation| per step. MuJoCo Warp
  computes in float32, so the worlds part at rounding and, once contacts begin, chaotically:
  ``REPLAY_CLOSE`` is the tolerance over the first ``REPLAY_STEPS`` steps.
- **task maths on the same states**: at every state of the CPU replay, the Warp world is set to
  that state (``WarpWorlds.set_worlds`` + ``forward``) and the task's observation, rewards (every
  reward the task has but gymnasium-robotics' own) and goals are computed from both frames by the
  same functions: the largest |Δ| and whether every goal and success flag agrees.
- **frames of the same state**: each camera at the task's resolution, the ray tracer's frame
  against MuJoCo's OpenGL one of the same CPU state (``WarpCameraRenderer`` draws the poses the
  OpenGL scene draws): mean |Δ| (0..1) and SSIM (scikit-image's ``structural_similarity``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ... import simcheck
from ...tasks.spec import camera_key, get_task

REPLAY_STEPS = simcheck.STEPS
"""Steps over which the replay must stay within ``REPLAY_CLOSE`` (the whole reference episode)."""
REPLAY_CLOSE = 1e-2
"""Largest |Δ state| over the replay still ``close``. Before the hand touches anything the two agree to
float32 rounding (~1e-7: door's first 9 steps); MuJoCo Warp's float32 contact solve then moves the
worlds apart by a few 1e-3 (door 2.6e-3 by step 20, bounded over 50 steps: ``warp_parity.md``). A
model or action-map mistake moves them by 1e-1 and more."""
MATHS_CLOSE = 1e-4
"""Largest |Δ| of an observation or reward computed from a Warp world set to a CPU state."""
FRAME_SSIM_CLOSE = 0.7
"""Smallest SSIM of a ray-traced frame against the OpenGL frame of the same state still ``close``
(no shadows, brighter lighting: calibrated on the four Adroit tasks, ``warp_parity.md``)."""


def _env(task: str, obs: str, **kw: Any):
    from .. import make

    return make(task, obs, **kw)


def replay(task: str, *, steps: int = simcheck.STEPS, seed: int = simcheck.SEED, reward: str = "v0") -> dict[str, Any]:
    """The replay comparison and the task-maths comparison (see the module docstring)."""
    import mujoco

    from .worlds import WarpWorlds

    spec = get_task(task)
    actions = simcheck.reference_actions(spec, steps, seed)
    cpu = _env(task, "state", reward=reward)
    twin = _env(task, "state", reward=reward)  # the Warp world's template: its own reset, same seed
    try:
        cpu.reset(seed=seed)
        twin.reset(seed=seed)
        worlds = WarpWorlds(twin, 1)
        worlds.set_worlds([0], [WarpWorlds.state_of(twin.model, twin.data)])
        worlds.forward()
        per_step, maths, flags = [], 0.0, True
        rewards = [k for k, fn in spec.rewards.items() if fn is not None]
        for a in actions:
            state, *_ = cpu.step(a)
            worlds.step(a[None])
            per_step.append(float(np.max(np.abs(spec.sim.observe(worlds.frame())[0] - state))))
        # task maths: a second world set to each of the CPU replay's states in turn
        check = WarpWorlds(twin, 1)
        cpu.reset(seed=seed)
        for a in actions:
            cpu.step(a)
            # the CPU step leaves positions of the last substep's start; recompute them for this qpos,
            # as the Warp world's forward does (the next step recomputes them anyway)
            mujoco.mj_forward(cpu.model, cpu.data)
            check.set_worlds([0], [WarpWorlds.state_of(cpu.model, cpu.data)])
            check.forward()
            fw, fc = check.frame(), cpu.frame()
            maths = max(maths, float(np.max(np.abs(spec.sim.observe(fw) - spec.sim.observe(fc)))))
            for k in rewards:
                maths = max(maths, float(np.max(np.abs(spec.rewards[k](fw) - spec.rewards[k](fc)))))
            flags &= bool(np.array_equal(spec.goal(fw), spec.goal(fc)))
            flags &= bool(np.array_equal(spec.sim.gym_success(fw), spec.sim.gym_success(fc)))
            for _, fn in spec.alt_goals.values():
                flags &= bool(np.array_equal(fn(fw), fn(fc)))
    finally:
        cpu.close()
        twin.close()
    head = max(per_step[:REPLAY_STEPS])
    return {
        "steps": steps,
        "max_abs_diff_first": head,
        "first_steps": min(REPLAY_STEPS, steps),
        "max_abs_diff": max(per_step),
        "per_step": per_step,
        "verdict": "close" if head <= REPLAY_CLOSE else "drifted",
        "maths_max_abs_diff": maths,
        "maths_flags_agree": flags,
        "maths_verdict": "close" if maths <= MATHS_CLOSE and flags else "drifted",
    }


def frames(task: str, *, size: int = 128, steps: int = 10, seed: int = simcheck.SEED) -> dict[str, Any]:
    """Per camera, mean |Δ| (0..1) and SSIM of the ray-traced frame against the OpenGL frame of the
    same states (the reset and ``steps`` steps of the replay's actions); the frames of the last
    state for a figure."""
    import mujoco
    from skimage.metrics import structural_similarity

    from .render import WarpCameraRenderer

    spec = get_task(task)
    env = _env(task, "pixels", width=size, height=size, quality="fast")
    try:
        env.reset(seed=seed)
        ray = WarpCameraRenderer(env, env.cameras, size, size)
        actions = simcheck.reference_actions(spec, steps, seed)
        stats: dict[str, dict[str, list[float]]] = {c: {"mad": [], "ssim": []} for c in env.cameras}
        pairs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for t in range(steps + 1):
            if t:
                env.step(actions[t - 1])
            mujoco.mj_forward(env.model, env.data)  # both renderers draw the poses of this qpos
            gl = env.render_all()
            rt = {k: v[0].cpu().numpy() for k, v in ray.render_all(env.model, env.data).items()}
            for i, c in enumerate(env.cameras):
                a, b = gl[camera_key(i, c)], rt[camera_key(i, c)]
                stats[c]["mad"].append(float(np.abs(a.astype(np.float64) - b).mean() / 255.0))
                stats[c]["ssim"].append(float(structural_similarity(a, b, channel_axis=2, data_range=255)))
                pairs[c] = (a, b)
    finally:
        env.close()
    out = {}
    for c, s in stats.items():
        ssim = float(np.mean(s["ssim"]))
        out[c] = {
            "size": size,
            "states": steps + 1,
            "mean_abs_diff": float(np.mean(s["mad"])),
            "ssim": ssim,
            "verdict": "close" if ssim >= FRAME_SSIM_CLOSE else "drifted",
        }
    return {"cameras": out, "last": pairs}


def with_warp(fp: dict[str, Any], task: str, env_kwargs: dict[str, Any], *, pixels: bool) -> dict[str, Any]:
    """A run's simulation fingerprint (``simcheck.fingerprint`` of the MuJoCo C side) completed for
    ``--sim warp``: the simulator and its device named, the replay and task-maths comparisons, and
    for pixel runs each camera's frame comparison at the run's resolution, in ``render`` (so the
    report's render setups tell ray-traced runs from OpenGL ones). The verdict is the worst of all."""
    from importlib import metadata

    from . import bit_deterministic, device_name

    device = device_name()
    rep = replay(task, reward=env_kwargs.get("reward", "v0") if env_kwargs.get("reward") != "dense" else "v0")
    rep.pop("per_step")
    record: dict[str, Any] = {
        "device": device,
        "versions": {p: _version(metadata, p) for p in ("mujoco-warp", "warp-lang")},
        "bit_deterministic": bit_deterministic(device),
        "replay": rep,
    }
    out = {**fp, "sim": "warp", "warp": record}
    verdicts = [fp.get("verdict"), rep["verdict"], rep["maths_verdict"]]
    if pixels:
        size = int(env_kwargs.get("width", 128))
        try:
            cams = frames(task, size=size, steps=2)["cameras"]
        except Exception as exc:  # no OpenGL to compare with (a headless GPU without EGL): say so
            cams = {"verdict": "unchecked", "hint": f"no OpenGL frame to compare with ({type(exc).__name__}: {exc})"}
        out["render"] = cams
        out["quality"] = "raytrace"
        verdicts += [c["verdict"] for c in cams.values() if isinstance(c, dict)]
    order = ("identical", "close", "no reference", "unchecked", "drifted")
    out["verdict"] = max((v for v in verdicts if v in order), key=order.index, default="no reference")
    from ... import simcheck

    out["setup"] = simcheck.setup_id(out)
    out["render_setup"] = simcheck.render_setup_id(out)
    return out


def _version(metadata: Any, name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None
