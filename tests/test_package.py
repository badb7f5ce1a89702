"""Packaging: a cheap `import hindex_rl` (no torch, mujoco or GL setup), the public names, the dist name."""

from __future__ import annotations

import json
import subprocess
import sys


def _fresh(code: str) -> dict:
    env_code = "import os; os.environ.pop('MUJOCO_GL', None); os.environ.pop('PYOPENGL_PLATFORM', None)\n"
    out = subprocess.run([sys.executable, "-c", env_code + code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_hindex_rl_loads_neither_mujoco_nor_torch_nor_gl() -> None:
    got = _fresh(
        "import sys, os, json, hindex_rl, hindex_rl.config, hindex_rl.tasks\n"
        "print(json.dumps({'heavy': [m for m in ('mujoco', 'torch', 'gymnasium_robotics', 'OpenGL') "
        "if m in sys.modules], 'gl': os.environ.get('MUJOCO_GL'), 'tasks': hindex_rl.list_tasks()}))"
    )
    adroit = ["door", "hammer", "pen", "relocate"]
    dexmv = [
        "pour",
        "place_inside",
        *[
            f"relocate_{o}"
            for o in (
                "foam_brick",
                "sugar_box",
                "mug",
                "mustard_bottle",
                "tomato_soup_can",
                "potted_meat_can",
                "large_clamp",
            )
        ],
    ]
    assert got == {"heavy": [], "gl": None, "tasks": adroit + dexmv}  # 13 tasks, registered without mujoco


def test_public_names_resolve_lazily() -> None:
    got = _fresh(
        "import sys, json, hindex_rl\n"
        "names = [n for n in hindex_rl.__all__ if getattr(hindex_rl, n, None) is None]\n"
        "print(json.dumps({'missing': names, 'mujoco': 'mujoco' in sys.modules}))"
    )
    assert got == {"missing": [], "mujoco": True}  # resolving `make` set up the envs


def test_distribution_name_is_not_the_unrelated_hindex_package() -> None:
    from importlib.metadata import distribution

    import hindex_repr

    dist = distribution(hindex_repr.DISTRIBUTION)
    assert dist.metadata["Name"] == "hindex-dex" != "hindex"
    assert "hindex-rl" in {e.name for e in dist.entry_points}


def test_the_foundation_imports_without_torch() -> None:
    """errors, io, rundir, version and cli_app are the torch-free core (lazy package init)."""
    code = "import hindex_repr.errors, hindex_repr.io, hindex_repr.rundir, hindex_repr.version, hindex_repr.cli_app"
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", code], capture_output=True, text=True, check=True)
    imported = [line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines() if "|" in line]
    assert "hindex_repr.rundir" in imported
    assert not [m for m in imported if m.split(".")[0] in ("torch", "numpy", "torchvision", "timm")]
