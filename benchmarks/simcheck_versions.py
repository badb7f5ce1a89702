"""The replay check on each mujoco version: every shipped reference key replayed on the installed
mujoco and on each ``--mujoco DIR`` (a folder holding another mujoco first on the path:
``pip install --no-deps --target DIR mujoco==X mujoco-core==X``; 3.x has no mujoco-core), each in a
fresh process. Per key: the verdict a run sees (against that version's own references where they
are shipped) and the max |diff| from the primary (4.1.0) states. Writes
``benchmarks/results/simcheck_versions.{csv,md}``.

    python benchmarks/simcheck_versions.py --mujoco /tmp/mj4.1.0 --mujoco /tmp/mj4.0.1 --mujoco /tmp/mj3.17.0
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
import json
from hindex_rl.envs import gl
gl.configure()
import mujoco
import numpy as np
from hindex_rl import simcheck
from hindex_rl.envs import make
from hindex_rl.tasks import get_task
rows = []
folder = simcheck.reference_dir()
for key in sorted(p.name.removesuffix(".safetensors") for p in folder.glob("*.safetensors") if "@" not in p.name):
    task, _, scene = key.partition("__")
    spec = get_task(task)
    kw = spec.scene_kwargs(scene) if scene else {}
    row = {"mujoco": mujoco.__version__, "key": key}
    try:
        fp = simcheck.fingerprint(spec, kw)
        primary = simcheck.Reference.load(key)
        env = make(spec, "state", **kw)
        try:
            states = simcheck.replay_states(env, primary.actions)
        finally:
            env.close()
        ref = fp["reference"]
        row.update(checked_against=ref["recorded_on"]["mujoco"], verdict=fp["verdict"],
                   max_abs_diff=fp["replay"]["max_abs_diff"],
                   vs_primary=float(np.max(np.abs(states - primary.states))))
    except Exception as exc:
        row.update(verdict="error", error=f"{type(exc).__name__}: {exc}"[:120])
    rows.append(row)
print("JSON" + json.dumps(rows))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--mujoco", type=Path, action="append", default=[], help="a folder holding another mujoco")
    args = ap.parse_args()
    base = {**os.environ, "HINDEX_DATA_DIR": os.environ.get("HINDEX_DATA_DIR", str(REPO.parent / "shared" / "data"))}
    rows = []
    for folder in [None, *args.mujoco]:
        env = dict(base)
        if folder is not None:
            env["PYTHONPATH"] = f"{folder}{os.pathsep}{base.get('PYTHONPATH', '')}".rstrip(os.pathsep)
        res = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True, timeout=1800)
        line = next((ln for ln in res.stdout.splitlines() if ln.startswith("JSON")), None)
        if res.returncode != 0 or line is None:
            print(f"{folder}: failed\n{res.stderr[-1500:]}", file=sys.stderr)
            continue
        rows += json.loads(line[4:])
        print(f"{folder or 'installed'}: {len(rows)} rows", flush=True)
    write_results(
        "simcheck_versions",
        rows,
        "The replay check on each mujoco version, every shipped reference",
        notes=[
            "verdict: what a run on that mujoco records (against that version's own states where shipped; "
            "checked_against names the one used); close <= 1e-6.",
            "vs_primary: max |replayed - stored| against the primary references (recorded with mujoco 4.1.0), "
            "over the reference's 50 steps: how far that mujoco's physics is from 4.1.0's.",
        ],
    )


if __name__ == "__main__":
    main()
