"""How long `import hindex_rl` takes in a fresh interpreter, against `import torch` and `import mujoco`.

Each figure is the median over fresh interpreters (``python -X importtime`` is not used: this is
the wall time a user waits), measured side by side in one run.

    python benchmarks/import_time.py --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

CASES = {
    "python (nothing)": "pass",
    "import hindex_rl": "import hindex_rl",
    "import hindex_rl.config": "import hindex_rl.config",
    "import torch": "import torch",
    "import mujoco": "import mujoco",
    "import hindex_repr": "import hindex_repr",
    "import hindex_repr.errors, .rundir": "import hindex_repr.errors, hindex_repr.rundir",
    "hindex_repr.load_encoder (zoo)": "import hindex_repr; hindex_repr.list_encoders()",
    "hindex_rl.make('door')": "import hindex_rl; hindex_rl.make('door', obs='state')",
}


def wall(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    base = statistics.median(wall("pass") for _ in range(args.repeats))
    rows = []
    for name, code in CASES.items():
        t = statistics.median(wall(code) for _ in range(args.repeats))
        rows.append({"case": name, "wall_s": t, "over_bare_python_s": t - base})
    torch_s = next(r["over_bare_python_s"] for r in rows if r["case"] == "import torch")
    for r in rows:
        r["ratio_to_import_torch"] = r["over_bare_python_s"] / torch_s
    write_results(
        "import_time",
        rows,
        "Import time in a fresh interpreter",
        notes=[
            f"median of {args.repeats} fresh interpreters per case; 'over bare python' subtracts the "
            "interpreter's own start-up",
            "`import hindex_rl` loads the task registry and configs only: no torch, mujoco or GL set-up",
        ],
    )


if __name__ == "__main__":
    main()
