"""Calibrating the simulation fingerprint's tolerances: each setup checked against the shipped
references (``hindex_rl/data/sim-reference``), per task and render quality.

Setups, each in a fresh process: the reference one (OSMesa, the installed mujoco), Mesa's EGL
(software, llvmpipe) where libEGL exists, and, with ``--old-mujoco DIR`` (a folder holding
another mujoco, e.g. ``pip install --no-deps --target DIR mujoco==4.0.1``), that mujoco first
on the path. Writes ``benchmarks/results/simcheck_calibration.{csv,md}``.

    python benchmarks/simcheck_calibration.py --old-mujoco /tmp/mj401
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

REPO = Path(__file__).resolve().parents[1]
CHECK = """
import json, sys
from hindex_rl import simcheck
from hindex_rl.tasks import get_task
out = []
for task in sys.argv[1].split(","):
    for quality in ("fast", "full"):
        spec = get_task(task)
        fp = simcheck.fingerprint(spec, {"quality": quality}, pixels=True)
        render = {c: r for c, r in (fp.get("render") or {}).items() if isinstance(r, dict) and "mean_abs_diff" in r}
        out.append({"task": task, "quality": quality, "mujoco": fp["versions"]["mujoco"],
                    "gl": f"{fp['gl']['backend']} / {fp['gl']['renderer']}",
                    "replay_max_abs_diff": fp["replay"].get("max_abs_diff"), "replay": fp["replay"]["verdict"],
                    "render_mean_abs_diff": max((r["mean_abs_diff"] for r in render.values()), default=None),
                    "render_max_abs_diff": max((r["max_abs_diff"] for r in render.values()), default=None),
                    "render": ",".join(sorted({r["verdict"] for r in render.values()})) or "no reference",
                    "verdict": fp["verdict"]})
print("JSON" + json.dumps(out))
"""


def run(setup: str, env: dict, tasks: str) -> list[dict]:
    res = subprocess.run([sys.executable, "-c", CHECK, tasks], env=env, capture_output=True, text=True, timeout=1800)
    line = next((ln for ln in res.stdout.splitlines() if ln.startswith("JSON")), None)
    if res.returncode != 0 or line is None:
        print(f"{setup}: failed\n{res.stderr[-1500:]}", file=sys.stderr)
        return []
    return [{"setup": setup, **r} for r in json.loads(line[4:])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--tasks", default="door,hammer,pen,relocate")
    ap.add_argument("--old-mujoco", type=Path, default=None)
    args = ap.parse_args()
    base = {**os.environ, "HINDEX_DATA_DIR": os.environ.get("HINDEX_DATA_DIR", str(REPO.parent / "shared" / "data"))}
    setups = [("reference setup (OSMesa)", {**base, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}),
              ("Mesa EGL (software)", {**base, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"})]  # fmt: skip
    if args.old_mujoco:
        path = f"{args.old_mujoco}{os.pathsep}{base.get('PYTHONPATH', '')}".rstrip(os.pathsep)
        setups.append((f"other mujoco ({args.old_mujoco.name}), OSMesa",
                       {**base, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa", "PYTHONPATH": path}))  # fmt: skip
    rows = []
    for name, env in setups:
        got = run(name, env, args.tasks)
        rows += got
        for r in got:
            print(r, flush=True)
    write_results(
        "simcheck_calibration",
        rows,
        "Simulation fingerprint: each setup against the shipped references",
        notes=[
            "replay: max |replayed - stored| state value over the reference's 50 steps; close <= 1e-6.",
            "render: the worst camera's mean and max |difference| (0..255) of the first frame at 64 px (rendered at "
            "128, area-downsampled); close <= 2.0 mean.",
            "The references were recorded with the reference setup's mujoco and OSMesa on the machine named above.",
        ],
    )


if __name__ == "__main__":
    main()
