"""The README's main job, timed end to end: `hindex-rl sweep --protocol quick --encoders state,rrl`.

Runs the sweep (with ``--allow-random-weights`` where the official rrl weights are absent: the
same compute, labelled RANDOM WEIGHTS) in a fresh ``$HINDEX_HOME`` unless ``--from SWEEP`` names
a finished one, and writes ``benchmarks/results/main_job.{csv,md}``: each trial's wall time and
success, the total, the backend and precision ``auto`` chose, and the machine.

    python benchmarks/main_job.py                     # ~30 min on 2 AVX2 cores
    python benchmarks/main_job.py --from runs/sweep-1 --total-s 1790
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

COMMAND = ["hindex-rl", "sweep", "--protocol", "quick", "--encoders", "state,rrl", "--allow-random-weights"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--from", dest="sweep", type=Path, help="tabulate this finished sweep instead of running one")
    ap.add_argument("--total-s", type=float, help="with --from: the measured end-to-end wall time")
    args = ap.parse_args()
    total = args.total_s
    sweep = args.sweep
    if sweep is None:
        tmp = Path(tempfile.mkdtemp(prefix="hindex-main-job-"))
        sweep = tmp / "runs" / "sweep-1"
        env = {**os.environ, "HINDEX_HOME": str(tmp / "home")}
        t0 = time.perf_counter()
        subprocess.run([*COMMAND, "--out", str(sweep)], check=True, env=env)
        total = time.perf_counter() - t0
    doc = json.loads((sweep / "sweep.json").read_text())
    rows = []
    for name, t in doc["trials"].items():
        cfg = json.loads((sweep / name / "config.json").read_text())
        pix = cfg.get("features", {}).get("extractors", {}).get("pixels") or {}
        backend = pix.get("backend", {})
        rows.append(
            {
                "trial": name,
                "status": t["status"],
                "eval_success": t.get("eval_success"),
                "wall_s": round(float(t.get("wall_s") or 0), 1),
                "backend": f"{backend.get('backend', '-')} {backend.get('precision', '')}".strip(),
                "weights": "RANDOM WEIGHTS" if pix.get("pretrained") is False else ("-" if not pix else "pretrained"),
            }
        )
    lib = json.loads((sweep / rows[0]["trial"] / "config.json").read_text())["library"]
    notes = [
        f"command: `{' '.join(COMMAND)} --out runs/sweep-1` (the README's main job, plus --allow-random-weights "
        "because the official rrl weights cannot be downloaded here: same compute, labelled).",
        f"end-to-end wall time: {total:.0f} s ({total / 60:.1f} min)" if total else "end-to-end wall time: not given",
        f"trials ran on: {lib.get('machine', 'the machine above (this sweep predates the field)')}; torch "
        f"{lib.get('torch')}, python {lib.get('python')}.",
        "wall_s per trial: the first pixel trial of a task renders and encodes the demos (cached for the other "
        "seeds); every pixel trial then renders and encodes its 5 x 200 evaluation steps.",
        "statistic: eval success at the last (only) evaluation, 5 episodes; seeds 0, 1, 2.",
    ]
    md = write_results("main_job", rows, "The README's main job, end to end", notes=notes)
    print(f"wrote {md}")


if __name__ == "__main__":
    main()
