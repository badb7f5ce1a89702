"""Two or more learning curves side by side, iteration by iteration: is a code change the same maths?

Reads runs' ``metrics.csv`` files (label=path) and writes, for each iteration they share, every
run's ``train_return`` and ``eval_return`` and each run's relative difference from the first
one, into ``benchmarks/results/<stem>.{csv,md}``. Runs of the same seed and config whose maths is
unchanged agree to float rounding for the first iterations and then part (the rollouts are
chaotic); a systematic change shows from the first iteration.

    python benchmarks/compare_curves.py --stem dapg_state_ab_10it --iterations 10 \\
        old=runs/old/metrics.csv new=runs/new/metrics.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

from hindex_repr.rundir import read_metrics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", nargs="+", help="label=path/to/metrics.csv; the first is the reference")
    ap.add_argument("--stem", default="curves")
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--title", default="Learning curves, iteration by iteration")
    ap.add_argument("--note", action="append", default=[], help="a line for the results file (repeatable)")
    args = ap.parse_args()
    curves = {}
    for item in args.runs:
        label, sep, path = item.partition("=")
        if not sep:
            ap.error(f"{item!r}: give label=path/to/metrics.csv")
        curves[label] = {int(r["iteration"]): r for r in read_metrics(Path(path))}
    ref = next(iter(curves))
    shared = sorted(set.intersection(*(set(c) for c in curves.values())))[: args.iterations + 1]
    rows = []
    for it in shared:
        row: dict = {"iteration": it}
        for key in ("train_return", "eval_return"):
            base = curves[ref][it].get(key)
            for label in curves:
                row[f"{key} {label}"] = curves[label][it].get(key)
            for label in list(curves)[1:]:
                v = curves[label][it].get(key)
                known = v is not None and base is not None
                row[f"{key} {label} rel. diff"] = abs(v - base) / abs(base) if known else None
        rows.append(row)
    write_results(args.stem, rows, args.title, notes=args.note)


if __name__ == "__main__":
    main()
