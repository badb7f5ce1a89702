"""Headless OpenGL backend selection for MuJoCo (EGL on GPU machines, OSMesa on CPU).

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so this module must
be imported before it; ``hindex_rl.envs`` does so. An explicit ``MUJOCO_GL`` always wins.
"""

from __future__ import annotations

import ctypes.util
import functools
import os
import sys
from pathlib import Path

from hindex_repr.errors import RenderBackendError
from hindex_repr.import_guard import load_triton_first

_SYSTEM_PACKAGE = {"egl": "libegl1 (plus the NVIDIA driver's EGL vendor library)", "osmesa": "libosmesa6"}


def _has_gpu() -> bool:
    return Path("/dev/nvidia0").exists() or Path("/dev/dri/renderD128").exists()


_VALID_GL = {"Linux": ("egl", "osmesa", "glfw", "glx"), "Windows": ("glfw", "wgl"), "Darwin": ("glfw", "cgl")}
"""The ``MUJOCO_GL`` backends mujoco accepts on each platform (besides on/off switches)."""
_GL_SWITCHES = ("enable", "enabled", "on", "true", "1", "disable", "disabled", "off", "false", "0")


def check_backend_name(value: str) -> None:
    """Raise ``RenderBackendError`` (one line) unless mujoco accepts ``MUJOCO_GL=value`` here;
    mujoco itself would raise a bare RuntimeError from deep inside its import."""
    import platform

    valid = _VALID_GL.get(platform.system(), ("glfw",))
    if value and value not in valid and value not in _GL_SWITCHES:
        raise RenderBackendError(
            f"MUJOCO_GL={value!r} is not a MuJoCo GL backend; expected one of {', '.join(valid)} (egl: a GPU or "
            "Mesa's EGL, osmesa: CPU-only machines); unset MUJOCO_GL to let hindex choose, or e.g. "
            "export MUJOCO_GL=osmesa"
        )


def choose_backend() -> str:
    """The backend to use: ``$MUJOCO_GL`` if set, else EGL with a GPU, else OSMesa (or EGL
    when only EGL is installed)."""
    explicit = os.environ.get("MUJOCO_GL", "").strip().lower()
    check_backend_name(explicit)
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
        load_triton_first()  # the other order segfaults: see hindex_repr.import_guard
    return backend


def backend_in_use() -> str:
    """The GL backend MuJoCo uses in this process."""
    return os.environ.get("MUJOCO_GL", "glfw").lower() or "glfw"


SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "swiftshader", "software rasterizer")
"""Substrings of ``GL_RENDERER`` that name a CPU rasteriser (Mesa's, Google's)."""


@functools.cache
def renderer_string() -> str | None:
    """``GL_RENDERER`` of a context made with the backend in use (e.g. ``llvmpipe (LLVM 15.0.6,
    256 bits)``, ``NVIDIA H100 80GB HBM3/PCIe/SSE2``); None when no context can be made here.
    One 1x1 context per process, made on first call and freed at once."""
    try:
        import mujoco
        from OpenGL import GL
    except ImportError:
        return None
    try:
        ctx = mujoco.GLContext(1, 1)
        ctx.make_current()
    except Exception:  # no display, no EGL device, no libOSMesa: mujoco raises several types
        return None
    try:
        raw = GL.glGetString(GL.GL_RENDERER)
        return raw.decode(errors="replace") if raw else None
    except Exception:
        return None
    finally:
        ctx.free()


def is_software_gl() -> bool:
    """Whether frames are rasterised on the CPU, read from the GL context itself: OSMesa always,
    and EGL or GLX whose ``GL_RENDERER`` is llvmpipe, softpipe, swrast or SwiftShader (Mesa's EGL on
    a machine with no GPU). Shadows and multisampling cost far more there."""
    if backend_in_use() == "osmesa":
        return True
    name = (renderer_string() or "").lower()
    return any(s in name for s in SOFTWARE_RENDERERS)


def gl_record() -> dict[str, str | bool | None]:
    """The GL backend, its renderer string and whether it rasterises in software (run configs)."""
    return {"backend": backend_in_use(), "renderer": renderer_string(), "software": is_software_gl()}


def missing_backend_error(exc: BaseException) -> RuntimeError:
    """An error (a ``HindexError``) that names the system package to install for the active backend."""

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
