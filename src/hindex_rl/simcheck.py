"""Did the simulator or the renderer change under this run? A fingerprint checked at run start.

A published number rests on the physics and the pixels being what they were when it was made:
an mj_envs update once changed the visuals and took a pipeline to 0 % (r3m#16), and mujoco
4.0.1 -> 4.1.0 moves door's demo replays (~1e-17 on the first steps, ~0.8 on a coordinate by
step 200). So every run records, before training, a **simulation fingerprint**:

- the versions that make the simulation (mujoco, gymnasium-robotics, the DexMV asset manifest),
  the GL backend, its ``GL_RENDERER`` and the render quality actually used;
- **replay**: a reference episode shipped with the library (``hindex_rl/data/sim-reference``:
  a reset seed and ``STEPS`` actions, with the state observations they gave on the recording
  setup) is replayed and the largest |replayed - stored| is taken;
- **render** (pixel runs): the first frame of that episode from each camera at the run's quality,
  rendered at ``RENDER_SIZE`` and area-downsampled to ``REFERENCE_SIZE``, against the shipped PNG.

Each part gets a verdict, ``identical`` (bit for bit), ``close`` (within the tolerances below,
calibrated on the setups named in docs/sweeps.md) or ``drifted``; the run's verdict is the worst.
A drifted run warns with one line naming what moved; ``--strict-sim`` refuses to start instead.
Sweep reports list the distinct fingerprints of their trials and flag a table that mixes them.

``hindex-rl simcheck --task door`` prints a fingerprint; ``--record DIR`` writes references.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from importlib import metadata, resources
from pathlib import Path
from typing import Any

import numpy as np

from hindex_repr.errors import SimulationDriftError
from hindex_repr.figures import atomic_save_image
from hindex_repr.hardware import machine_line
from hindex_repr.tensors import read_safetensors, save_safetensors_atomic

from .tasks.spec import TaskSpec, camera_key, get_task

log = logging.getLogger("hindex_rl.simcheck")
STEPS = 50
"""Control steps of the reference episode that are replayed."""
SEED = 0
"""The reference episode's reset seed."""
RENDER_SIZE = 128
REFERENCE_SIZE = 64
"""Frames are rendered at RENDER_SIZE and stored area-downsampled to REFERENCE_SIZE."""
REPLAY_CLOSE = 1e-6
"""Largest |replayed - stored| state value still ``close`` (above: ``drifted``)."""
RENDER_CLOSE = 2.0
"""Largest mean |difference| per pixel and channel (0..255) still ``close``."""
VERDICTS = ("identical", "close", "drifted")


def reference_dir() -> Path:
    """The shipped references (package data)."""
    return Path(str(resources.files("hindex_rl") / "data" / "sim-reference"))


def reference_key(spec: TaskSpec, env_kwargs: dict) -> str:
    """File stem of a task's reference: the task, and a DexMV task's scene."""
    scene = env_kwargs.get("scene")
    return spec.name if scene in (None, "rl") else f"{spec.name}__{scene}"


def reference_actions(spec: TaskSpec, steps: int = STEPS, seed: int = SEED) -> np.ndarray:
    """A smooth random action sequence in [-1, 1] (an AR(1) walk): the hand moves through its
    range, so the replay exercises the actuators, joints and whatever contacts arise."""
    rng = np.random.default_rng(seed)
    a = np.zeros(spec.act_dim)
    out = np.empty((steps, spec.act_dim))
    for t in range(steps):
        a = np.clip(0.9 * a + 0.3 * rng.standard_normal(spec.act_dim), -1.0, 1.0)
        out[t] = a
    return out


@dataclass(frozen=True)
class Reference:
    """A task's shipped reference episode (see the module docstring)."""

    key: str
    actions: np.ndarray
    states: np.ndarray
    meta: dict[str, Any]
    folder: Path

    @classmethod
    def load(cls, key: str, folder: Path | None = None) -> Reference | None:
        folder = folder or reference_dir()
        path = folder / f"{key}.safetensors"
        if not path.is_file():
            return None
        tensors, raw = read_safetensors(path)
        meta = {k: json.loads(v) if k in ("seed", "steps", "recorded_on", "scene") else v for k, v in raw.items()}
        return cls(key, tensors["actions"].double().numpy(), tensors["states"].double().numpy(), meta, folder)

    def frame(self, camera: str, quality: str) -> np.ndarray | None:
        """The stored first frame of ``camera`` at ``quality`` (uint8 HxWx3), or None."""
        from PIL import Image

        path = self.folder / f"{self.key}__{camera}__{quality}.png"
        return np.asarray(Image.open(path).convert("RGB")) if path.is_file() else None


def simulation_versions(spec: TaskSpec, env_kwargs: dict) -> dict[str, Any]:
    """The installed versions that make ``spec``'s simulation (and DexMV's asset manifest)."""
    out: dict[str, Any] = {}
    for name in ("mujoco", "gymnasium", "gymnasium-robotics"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    if spec.suite == "dexmv":
        from .envs.dexmv_assets import assets_record

        out["dexmv_assets"] = assets_record(env_kwargs.get("assets_dir")).get("manifest_sha256")
    return out


def _verdict(diff: float, close: float) -> str:
    return "identical" if diff == 0 else "close" if diff <= close else "drifted"


def _worst(verdicts: list[str]) -> str:
    return max(verdicts, key=VERDICTS.index) if verdicts else "identical"


def downsample(frame: np.ndarray, size: int = REFERENCE_SIZE) -> np.ndarray:
    """Area-average a square uint8 frame to ``size`` x ``size`` (rounded to uint8)."""
    k = frame.shape[0] // size
    f = frame[: size * k, : size * k].reshape(size, k, size, k, 3).astype(np.float64).mean(axis=(1, 3))
    return np.round(f).astype(np.uint8)


def replay_states(env, actions: np.ndarray, seed: int = SEED) -> np.ndarray:
    """State observations after each of ``actions`` from ``env.reset(seed=seed)`` (a state env)."""
    env.reset(seed=seed)
    return np.stack([np.asarray(env.step(a)[0], np.float64) for a in actions])


def first_frames(env, seed: int = SEED) -> dict[str, np.ndarray]:
    """Each camera's frame after ``env.reset(seed=seed)``, downsampled (a pixel env)."""
    obs, _ = env.reset(seed=seed)
    return {c: downsample(obs[camera_key(i, c)]) for i, c in enumerate(env.cameras)}


def _check_kwargs(env_kwargs: dict) -> dict:
    """The env settings the check uses: the run's, less what only sizes or horizons a run."""
    drop = {"width", "height", "max_episode_steps", "camera"}
    return {k: v for k, v in env_kwargs.items() if k not in drop}


def fingerprint(
    task: str | TaskSpec,
    env_kwargs: dict | None = None,
    *,
    pixels: bool = False,
    references: Path | None = None,
    env_factory=None,
) -> dict[str, Any]:
    """The simulation fingerprint of a run of ``task`` with ``env_kwargs`` (see the module
    docstring); ``pixels`` adds the render check. ``env_factory(obs, **kwargs)`` builds the envs
    (default ``hindex_rl.envs.make``; tests pass one that patches the model)."""
    from .envs import gl, make
    from .envs.render import resolve_quality

    spec = get_task(task)
    kwargs = _check_kwargs(dict(env_kwargs or {}))
    build = env_factory or (lambda obs, **kw: make(spec, obs, **kw))
    key = reference_key(spec, kwargs)
    ref = Reference.load(key, references)
    quality = resolve_quality(kwargs.pop("quality", "auto"))
    out: dict[str, Any] = {
        "versions": simulation_versions(spec, kwargs),
        "gl": gl.gl_record(),
        "quality": quality,
        "reference": None if ref is None else {"key": key, "recorded_on": ref.meta.get("recorded_on")},
    }
    parts: list[str] = []
    if ref is None:
        out["replay"] = {"verdict": "no reference", "hint": f"no {key}.safetensors among the shipped references"}
    else:
        env = build("state", **{k: v for k, v in kwargs.items() if k not in ("cameras", "background")})
        try:
            states = replay_states(env, ref.actions, int(ref.meta.get("seed", SEED)))
        finally:
            env.close()
        diff = float(np.max(np.abs(states - ref.states))) if states.shape == ref.states.shape else float("inf")
        out["replay"] = {"steps": len(ref.actions), "max_abs_diff": diff, "verdict": _verdict(diff, REPLAY_CLOSE)}
        parts.append(out["replay"]["verdict"])
    if pixels:
        out["render"] = {}
        cams = tuple(kwargs.get("cameras") or spec.cameras)
        unseen = kwargs.get("background") is not None or kwargs.get("arena", 0) or "visuals" in kwargs
        if ref is not None and not unseen:
            env = build("pixels", **{**kwargs, "cameras": cams, "quality": quality,
                                     "width": RENDER_SIZE, "height": RENDER_SIZE})  # fmt: skip
            try:
                frames = first_frames(env, int(ref.meta.get("seed", SEED)))
            finally:
                env.close()
            for cam, frame in frames.items():
                stored = ref.frame(cam, quality)
                if stored is None:
                    out["render"][cam] = {"verdict": "no reference"}
                    continue
                d = np.abs(frame.astype(np.int16) - stored.astype(np.int16))
                mean = float(d.mean())
                out["render"][cam] = {"mean_abs_diff": mean, "max_abs_diff": int(d.max()),
                                      "verdict": _verdict(mean if d.any() else 0.0, RENDER_CLOSE)}  # fmt: skip
                parts.append(out["render"][cam]["verdict"])
        else:
            why = "an unseen scene (background / arena / visuals) has no reference frame" if unseen else "no reference"
            out["render"] = {"verdict": "no reference", "hint": why}
    out["verdict"] = _worst(parts) if parts else "no reference"
    out["setup"] = setup_id(out)
    out["render_setup"] = render_setup_id(out)
    return out


def setup_id(fp: dict[str, Any]) -> str:
    """Short id of the simulator a run used: versions, GL renderer and the replay verdict. Runs
    with the same id simulated the same physics; a sweep table mixing ids is flagged."""
    parts = {
        "versions": fp.get("versions"),
        "gl": {k: (fp.get("gl") or {}).get(k) for k in ("backend", "renderer")},
        "replay": (fp.get("replay") or {}).get("verdict"),
    }
    if fp.get("sim", "mujoco") != "mujoco":  # MuJoCo runs keep the ids they always had
        warp = fp.get("warp") or {}
        parts["sim"] = {"sim": fp["sim"], "device": warp.get("device"), "versions": warp.get("versions")}
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:12]


def render_setup_id(fp: dict[str, Any]) -> str | None:
    """Short id of what a pixel run's frames were rendered with (quality and each camera's
    verdict); None for a state run, which renders nothing (so state and pixel rows never count
    as mixed for that)."""
    render = fp.get("render")
    if not render:
        return None
    verdicts = sorted((c, v.get("verdict")) for c, v in render.items() if isinstance(v, dict))
    parts = {"quality": fp.get("quality"), "render": verdicts or render.get("verdict")}
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:12]


def describe(fp: dict[str, Any]) -> str:
    """One line naming what moved (or that nothing did)."""
    moved = []
    rep = fp.get("replay") or {}
    if rep.get("verdict") in ("close", "drifted"):
        moved.append(f"replay {rep['verdict']} (max |diff| {rep['max_abs_diff']:.3g} over {rep['steps']} steps)")
    for cam, r in (fp.get("render") or {}).items():
        if isinstance(r, dict) and r.get("verdict") in ("close", "drifted"):
            moved.append(f"{cam} frame {r['verdict']} (mean |diff| {r['mean_abs_diff']:.2f}/255)")
    ref = (fp.get("reference") or {}).get("recorded_on") or {}
    against = f" against the reference recorded with mujoco {ref.get('mujoco')} / {ref.get('gl_renderer')}"
    versions = ", ".join(f"{k} {v}" for k, v in (fp.get("versions") or {}).items() if v)
    head = f"simulation {fp['verdict']}{against if ref else ''} ({versions}; GL {fp['gl'].get('renderer')})"
    return head + (": " + "; ".join(moved) if moved else "")


def enforce(fp: dict[str, Any], *, strict: bool, where: str = "") -> None:
    """Warn with one line when the simulation drifted; raise instead when ``strict``."""
    if fp.get("verdict") != "drifted":
        return
    line = f"{where}{describe(fp)}"
    if strict:
        raise SimulationDriftError(
            line + ". Refusing to start (--strict-sim): pin the recorded versions, or drop --strict-sim to run anyway"
        )
    # one line on stderr (logging's last-resort handler when none is configured; the sweep's log)
    log.warning("%s (numbers may not match runs on the reference setup; --strict-sim refuses)", line)


def record(task: str | TaskSpec, out: Path, *, scene: str | None = None, qualities=("fast", "full")) -> list[Path]:
    """Write ``task``'s reference (episode and frames) into ``out``; returns the files written."""
    import torch

    from .envs import gl, make

    spec = get_task(task)
    kwargs = spec.scene_kwargs(scene) if scene else {}
    key = reference_key(spec, kwargs)
    actions = reference_actions(spec)
    env = make(spec, "state", **kwargs)
    try:
        states = replay_states(env, actions)
    finally:
        env.close()
    meta = {"task": spec.name, "seed": SEED, "steps": STEPS, "scene": kwargs.get("scene"),
            "recorded_on": {**simulation_versions(spec, kwargs), "gl_backend": gl.backend_in_use(),
                            "gl_renderer": gl.renderer_string(), "machine": machine_line()}}  # fmt: skip
    tensors = {"actions": torch.from_numpy(actions), "states": torch.from_numpy(states)}
    written = [save_safetensors_atomic(out / f"{key}.safetensors", tensors, meta)]
    for quality in qualities:
        env = make(spec, "pixels", **kwargs, quality=quality, width=RENDER_SIZE, height=RENDER_SIZE)
        try:
            frames = first_frames(env)
        finally:
            env.close()
        written += [atomic_save_image(f, out / f"{key}__{cam}__{quality}.png") for cam, f in frames.items()]
    return written


def run_fingerprint(task: str | TaskSpec, env_kwargs: dict | None, *, pixels: bool) -> dict[str, Any]:
    """The fingerprint a run (training, ``load_run(...).evaluate``) records for its env settings:
    ``fingerprint`` of the MuJoCo C side and, under ``sim="warp"``, MuJoCo Warp measured against it
    (``hindex_rl.envs.warp.parity.with_warp``; the frames check compares the ray tracer with OpenGL
    instead of OpenGL with the shipped references)."""
    spec = get_task(task)
    kwargs = dict(env_kwargs or {})
    sim = kwargs.pop("sim", "mujoco")
    fp = fingerprint(spec, kwargs, pixels=pixels and sim == "mujoco")
    if sim == "warp":
        from .envs.warp import parity

        fp = parity.with_warp(fp, spec.name, kwargs, pixels=pixels)
    return fp
