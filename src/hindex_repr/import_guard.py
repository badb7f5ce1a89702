"""Refuse, with a clear ``ImportError``, the one import order that kills the interpreter.

With ``MUJOCO_GL=osmesa`` (every CPU machine), ``import mujoco`` loads OSMesa's llvmpipe and its
LLVM; triton, which torchvision and timm pull in through ``torch._dynamo``, then loads its own
LLVM and the process dies with a segmentation fault. triton first, then mujoco, is fine:
``hindex_rl.envs`` loads triton before it imports mujoco. A notebook that imported mujoco
itself first gets this error instead of a dead kernel.
"""

from __future__ import annotations

import importlib.util
import os
import sys

FIX = (
    "import hindex_repr / hindex_rl (or `import triton`) before `import mujoco`, e.g. as the first "
    "line of the notebook, then restart the kernel"
)


def doomed_import_order() -> bool:
    """True when importing triton now would segfault (mujoco already loaded with OSMesa)."""
    return (
        "mujoco" in sys.modules
        and "triton" not in sys.modules
        and os.environ.get("MUJOCO_GL", "").strip().lower() == "osmesa"
        and importlib.util.find_spec("triton") is not None
    )


def load_triton_first() -> None:
    """Import triton now if it is installed and neither it nor mujoco is loaded yet: then mujoco
    with OSMesa may be imported in any order after. The one place the workaround lives (callers:
    ``hindex_rl``'s root under ``MUJOCO_GL=osmesa``, and the GL setup when it picks OSMesa).
    triton does not import torch."""
    if "triton" not in sys.modules and "mujoco" not in sys.modules and importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def check_import_order() -> None:
    """Raise ``ImportError`` (before torchvision/timm are imported) if the order would crash."""
    if doomed_import_order():
        raise ImportError(
            "mujoco was imported with MUJOCO_GL=osmesa before hindex: loading torchvision/timm now would "
            f"crash the interpreter (OSMesa's LLVM and triton's collide). {FIX}."
        )
