"""Headless OpenGL backend selection for MuJoCo (EGL on GPU machines, OSMesa on CPU).

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so this module must
be imported before it; ``hindex_rl.envs`` does so. An explicit ``MUJOCO_GL`` always wins.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from pathlib import Path

_SYSTEM_PACKAGE = {"egl": "libegl1 (plus the NVIDIA driver's EGL vendor library)", "osmesa": "libosmesa6"}


def _has_gpu() -> bool:
    return Path("/dev/nvidia0").exists() or Path("/dev/dri/renderD128").exists()


def choose_backend() -> str:
    """The backend to use: ``$MUJOCO_GL`` if set, else EGL with a GPU, else OSMesa (or EGL
    when only EGL is installed)."""
    explicit = os.environ.get("MUJOCO_GL", "").strip().lower()
    if explicit:
        return explicit
    if _has_gpu() and ctypes.util.find_library("EGL"):
        return "egl"
    if not ctypes.util.find_library("OSMesa") and ctypes.util.find_library("EGL"):
        return "egl"  # Mesa's EGL renders headless in software too
    return "osmesa"


def configure() -> str:
    """Set ``MUJOCO_GL`` (and PyOpenGL's platform) before mujoco is imported; return it."""
    backend = choose_backend()
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL", "").lower() != backend:
        # Too late to switch: mujoco has picked its backend already. Say nothing here;
        # render errors will name the backend actually in use.
        return os.environ.get("MUJOCO_GL", "glfw") or "glfw"
    os.environ["MUJOCO_GL"] = backend
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    if backend == "osmesa":
        _load_triton_first()
    return backend


def _load_triton_first() -> None:
    """Load triton's LLVM before OSMesa's llvmpipe: the other order segfaults.

    ``import mujoco`` with OSMesa followed by ``import triton`` (which torchvision and timm pull
    in through ``torch._dynamo``) kills the interpreter; triton first, then mujoco, is fine.
    """
    import importlib.util

    if "triton" not in sys.modules and "mujoco" not in sys.modules and importlib.util.find_spec("triton"):
        import triton  # noqa: F401


def backend_in_use() -> str:
    """The GL backend MuJoCo uses in this process."""
    return os.environ.get("MUJOCO_GL", "glfw").lower() or "glfw"


def is_software_gl() -> bool:
    """OSMesa renders on the CPU: shadows and multisampling cost far more there."""
    return backend_in_use() == "osmesa"


def missing_backend_error(exc: BaseException) -> RuntimeError:
    """An error (a ``HindexError``) that names the system package to install for the active backend."""
    from hindex_repr.errors import RenderBackendError

    backend = backend_in_use()
    if backend not in _SYSTEM_PACKAGE:
        return RenderBackendError(
            f"MuJoCo could not create an OpenGL context with the {backend!r} backend ({exc}). "
            "Headless machines need MUJOCO_GL=egl (GPU) or MUJOCO_GL=osmesa (CPU), set before "
            "mujoco is first imported: import hindex_rl.envs before mujoco, or export MUJOCO_GL."
        )
    pkg = _SYSTEM_PACKAGE[backend]
    return RenderBackendError(
        f"MuJoCo could not create an OpenGL context with MUJOCO_GL={backend} ({exc}). "
        f"Install {pkg} (e.g. `apt-get install -y {pkg.split()[0]}`), or set MUJOCO_GL=egl on a "
        "machine with a GPU / MUJOCO_GL=osmesa on a CPU-only machine."
    )
