"""Cameras the paper rendered from, added to the loaded model through ``mujoco.MjSpec``.

gymnasium-robotics ships ``fixed`` and ``vil_camera`` only; installed package files are
never edited. Euler angles are radians in MuJoCo's default ``xyz`` sequence, converted
exactly as the XML compiler would.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class CameraSpec:
    """A fixed camera on the world body."""

    name: str
    pos: tuple[float, float, float]
    euler: tuple[float, float, float] | None = None
    quat: tuple[float, float, float, float] | None = None
    fovy: float = 45.0

    def quaternion(self) -> np.ndarray:
        """(w, x, y, z) orientation."""
        if (self.euler is None) == (self.quat is None):
            raise ValueError(f"camera {self.name!r}: give exactly one of euler or quat")
        if self.quat is not None:
            q = np.asarray(self.quat, dtype=np.float64)
            return q / np.linalg.norm(q)
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, np.asarray(self.euler, dtype=np.float64), "xyz")
        return q


def add_cameras(spec: mujoco.MjSpec, cameras: tuple[CameraSpec, ...]) -> None:
    """Add ``cameras`` to the world body of ``spec``; a name clash is an error."""
    existing = {c.name for c in spec.cameras}
    for cam in cameras:
        if cam.name in existing:
            raise ValueError(f"camera {cam.name!r} already exists in the model")
        spec.worldbody.add_camera(name=cam.name, pos=list(cam.pos), quat=cam.quaternion(), fovy=cam.fovy)
        existing.add(cam.name)


def model_with_cameras(xml_path: str, cameras: tuple[CameraSpec, ...]) -> mujoco.MjModel:
    """Compile ``xml_path`` with extra cameras."""
    spec = mujoco.MjSpec.from_file(xml_path)
    add_cameras(spec, cameras)
    return spec.compile()


# The paper's cameras (H-InDex / RRL mj_envs fork).
DOOR_TOP = CameraSpec("top", pos=(0.0, 0.0, 1.5), euler=(0.0, 0.0, 3.14))
HAMMER_TOP = CameraSpec("top", pos=(0.0, 0.0, 1.1), euler=(0.0, 0.0, 3.14))
PEN_VIL_NEAR = CameraSpec("vil_camera_near", pos=(0.0, -0.8, 0.8), quat=(0.92388, 0.382683, 0.0, 0.0))
RELOCATE_CAM2 = CameraSpec("cam2", pos=(0.0, 0.8, 0.2), euler=(-1.57, 0.0, 3.14))
RELOCATE_CAM3 = CameraSpec("cam3", pos=(0.8, 0.0, 0.2), euler=(0.0, 1.57, 1.57))
