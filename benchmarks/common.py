"""Timing and result-writing helpers shared by the benchmark scripts."""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

RESULTS = Path(os.environ.get("HINDEX_BENCH_RESULTS") or Path(__file__).resolve().parent / "results")
"""Where results go: ``benchmarks/results/`` (``run_all.py --quick`` redirects to ``results/quick/``)."""


def time_call(fn: Callable[[], object], *, min_time: float = 1.0, min_reps: int = 2, warmup: int = 1) -> float:
    """Median-free simple timing: mean seconds per call over at least ``min_reps`` calls."""
    for _ in range(warmup):
        fn()
    reps, start = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - start < min_time:
        fn()
        reps += 1
    if torch.cuda.is_available():
        torch.cuda.synchronize()
    return (time.perf_counter() - start) / reps


def machine() -> str:
    """One line naming the hardware the numbers come from."""
    if torch.cuda.is_available():
        return f"{torch.cuda.get_device_name()} (CUDA), torch {torch.__version__}"
    from importlib import metadata

    from hindex_repr.hardware import machine_line

    try:
        sim = f", mujoco {metadata.version('mujoco')}"
    except metadata.PackageNotFoundError:
        sim = ""
    return f"CPU {machine_line()}, torch {torch.__version__}{sim}"


def write_results(stem: str, rows: Sequence[dict], title: str, notes: Sequence[str] = ()) -> Path:
    """Write ``results/<stem>.csv`` and a markdown table ``results/<stem>.md``."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))  # every row's columns, first-seen order
    rows = [{c: r.get(c, "") for c in cols} for r in rows]
    with open(RESULTS / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    lines = [f"# {title}", "", f"Machine: {machine()}", ""]
    lines += [f"- {n}" for n in notes]
    lines += ["", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    md = RESULTS / f"{stem}.md"
    md.write_text("\n".join(lines) + "\n")
    return md


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"
    return str(v)
