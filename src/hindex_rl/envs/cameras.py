"""Cameras the paper rendered from, added to the loaded model through ``mujoco.MjSpec``.

gymnasium-robotics ships ``fixed`` and ``vil_camera`` only; installed package files are
never edited. The cameras themselves are task data (``TaskSpec.extra_cameras``); Euler angles
are radians in MuJoCo's default ``xyz`` sequence, converted exactly as the XML compiler would.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from hindex_repr.errors import ConfigError

from ..tasks.spec import CameraSpec


def camera_quaternion(cam: CameraSpec) -> np.ndarray:
    """(w, x, y, z) orientation of a camera given by ``euler`` (xyz, radians) or ``quat``."""
    if (cam.euler is None) == (cam.quat is None):
        raise ConfigError(f"camera {cam.name!r}: give exactly one of euler or quat")
    if cam.quat is not None:
        q = np.asarray(cam.quat, dtype=np.float64)
        return q / np.linalg.norm(q)
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.asarray(cam.euler, dtype=np.float64), "xyz")
    return q


def add_cameras(spec: mujoco.MjSpec, cameras: tuple[CameraSpec, ...]) -> None:
    """Add ``cameras`` to the world body of ``spec``; a name clash is an error."""
    existing = {c.name for c in spec.cameras}
    for cam in cameras:
        if cam.name in existing:
            raise ConfigError(f"camera {cam.name!r} already exists in the model")
        spec.worldbody.add_camera(name=cam.name, pos=list(cam.pos), quat=camera_quaternion(cam), fovy=cam.fovy)
        existing.add(cam.name)


def model_with_cameras(
    xml_path: str,
    cameras: tuple[CameraSpec, ...],
    *,
    background: int | None = None,
    visuals: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjModel:
    """Compile ``xml_path`` with extra cameras (given ``visuals``, another published look of the
    scene, ``TaskSpec.visuals``; given ``background``, an unseen scene)."""
    return scene_spec(xml_path, cameras, background=background, visuals=visuals).compile()


def scene_spec(
    xml_path: str,
    cameras: tuple[CameraSpec, ...],
    *,
    background: int | None = None,
    visuals: Callable[[mujoco.MjSpec], None] | None = None,
) -> mujoco.MjSpec:
    """``model_with_cameras``' scene before compiling (MuJoCo Warp's model adds its site geoms to it)."""
    spec = mujoco.MjSpec.from_file(xml_path)
    add_cameras(spec, cameras)
    if visuals is not None:
        visuals(spec)
    if background is not None:
        from .backgrounds import apply_background

        apply_background(spec, background)
    return spec
