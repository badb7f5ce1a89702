"""How far the library's own estimates can be trusted: a sweep's predicted cost, and how often ``verify``
reads ``reproduced``.

- ``cost``: a tiny sweep per protocol of record, each trial's predicted wall time and peak memory
  (``--dry-run``'s probe) against what it took (``results/estimate_accuracy.*``);
- ``verify``: the operating characteristics of ``hindex-rl verify`` per reference set, by seeded
  simulation: P(reproduced) for a true reproduction at 3 / 5 / 10 seeds and for a true 15-point
  shift (``results/verify_operating.*``; docs/benchmarks.md quotes the summary).

    python benchmarks/estimates.py cost --protocols quick,bc
    python benchmarks/estimates.py verify --sets cortexbench --reps 500
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from hindex_rl.bench.operating import REPS, SEEDS, SHIFT, cell_characteristics, seeds_at_published_means, summary
from hindex_rl.bench.references import MARGIN, MAX_SEEDS, REFERENCE_SETS, load_references

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import subcommands, write_results

# --- cost (was estimate_accuracy.py) --------------------------------------------------------------

COST_DOC = """\
How well a sweep's predicted cost holds: a tiny sweep per protocol of record, each trial's predicted
wall time and peak memory (``--dry-run``'s probe, kept in ``sweep.json``) against what it took.

Each sweep is the protocol's own settings cut down to seconds (fewer iterations, demos, epochs and
evaluation episodes; the flags are in the table), two seeds, the ``state`` reference except where a
protocol needs an encoder (CortexBench's FLARE fusion: ``rrl`` at random weights, labelled so; the
same compute as the official weights). Writes ``benchmarks/results/estimate_accuracy.{csv,md}``:
per trial the predicted and actual wall time and peak memory and actual / predicted, with the share
of trials within 30 % of their prediction.

    HINDEX_DATA_DIR=/path/to/adroit-demos python benchmarks/estimates.py cost   # ~10 min on 2 cores
"""


TINY_DAPG = ["--iterations", "3", "--trajectories", "8", "--num-demos", "5", "--bc-epochs", "2", "--eval-episodes", "5"]

SWEEPS: dict[str, list[str]] = {
    "quick": ["--encoders", "state", "--tasks", "door"],
    "bc": ["--encoders", "state", "--tasks", "door", "--num-demos", "5", "--bc-epochs", "20", "--eval-episodes", "5"],
    "dapg": ["--encoders", "state", "--tasks", "door", *TINY_DAPG],
    "hindex": ["--encoders", "state", "--tasks", "door", *TINY_DAPG],
    "rrl": ["--encoders", "state", "--tasks", "door", *TINY_DAPG],
    "cortexbench": ["--encoders", "rrl", "--allow-random-weights", "--tasks", "pen", "--num-demos", "2",
                    "--demo-steps", "20", "--horizon", "20", "--bc-epochs", "5", "--eval-episodes", "2"],
    # README's main job as written (every trial of it: door and hammer, quick's three seeds), rrl at
    # random weights since none can be downloaded here: the same compute as the official ones
    "readme-main-job": ["--encoders", "state,rrl", "--allow-random-weights"],
}  # fmt: skip
"""sweep -> its flags (seeds: two per protocol, its own where it has them; the main job: all of quick's)."""
PROTOCOL = {"readme-main-job": "quick"}
"""A sweep that is not named for its protocol -> the protocol it runs."""

WITHIN = 0.30
"""A prediction holds when the actual wall time is within this fraction of it."""


def run_sweep(name: str, flags: list[str], root: Path) -> tuple[Path, tuple[float, float]]:
    """Run the sweep ``name`` into ``root/name``; returns the sweep folder and the 1-minute load
    average when it started and when it ended."""
    from hindex_rl.protocols import get_protocol

    protocol = PROTOCOL.get(name, name)
    seeds = get_protocol(protocol).seeds or (0, 1)
    seeds = ",".join(str(s) for s in (seeds if name in PROTOCOL else seeds[:2]))
    out = root / name
    cmd = [sys.executable, "-m", "hindex_rl.cli", "sweep", "--protocol", protocol, *flags, "--seeds", seeds,
           "--no-report", "--out", str(out)]  # fmt: skip
    load = os.getloadavg()[0]
    subprocess.run(cmd, check=True)
    return out, (load, os.getloadavg()[0])


def phase_pairs(predicted: dict[str, float], actual: dict[str, float]) -> str:
    """``start 0.2>0.1, demos 1.2>1.3, ...``: each phase's predicted and actual seconds (the trial's
    ``DONE.json``), the phases where either is at least 0.05 s; where a miss comes from."""
    pairs = []
    for k in dict.fromkeys([*predicted, *actual]):
        p, a = predicted.get(k, 0.0), actual.get(k)
        if max(p, a or 0.0) >= 0.05:
            pairs.append(f"{k} {p:.1f}>{'?' if a is None else f'{a:.1f}'}")
    return ", ".join(pairs)


def rows_of(protocol: str, flags: list[str], sweep: Path) -> list[dict]:
    """One row per trial: predicted and actual wall time and peak memory."""
    doc = json.loads((sweep / "sweep.json").read_text())
    out = []
    for name, t in doc["trials"].items():
        est = t.get("estimate") or {}
        wall, pred = t.get("wall_s"), est.get("wall_s")
        out.append({
            "protocol": protocol,
            "trial": name,
            "flags": " ".join(flags),
            "status": t["status"],
            "predicted_wall_s": round(pred, 1) if pred else "",
            "actual_wall_s": round(wall, 1) if wall else "",
            "actual_over_predicted": round(wall / pred, 2) if wall and pred else "",
            "within_30pct": bool(wall and pred and abs(wall / pred - 1) <= WITHIN),
            "predicted_peak_mem_mb": round(est.get("peak_mem_mb", 0)),
            "actual_peak_mem_mb": t.get("peak_mem_mb", ""),
            "mem_within_30pct": bool(t.get("peak_mem_mb") and est.get("peak_mem_mb")
                                     and abs(t["peak_mem_mb"] / est["peak_mem_mb"] - 1) <= WITHIN),
            "phases_predicted_to_actual_s": phase_pairs(est.get("phases") or {}, t.get("phases_s") or {}),
        })  # fmt: skip
    return out


def cost(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="estimates.py cost", description=COST_DOC, formatter_class=argparse.RawTextHelpFormatter
    )
    ap.add_argument("--protocols", default=",".join(SWEEPS), help=f"comma-separated subset of {', '.join(SWEEPS)}")
    ap.add_argument("--root", type=Path, action="append", default=[],
                    help="where the sweeps go (default: a temporary folder); with --from, one or more runs' roots, "
                         "each row labelled by its root's name")  # fmt: skip
    ap.add_argument(
        "--from",
        dest="done",
        action="store_true",
        help="tabulate the sweeps already under --root (finished trials only) instead of running them",
    )
    ap.add_argument("--note", action="append", default=[], help="a line for the results' notes (e.g. the load)")
    args = ap.parse_args(argv)
    if len(args.root) > 1 and not args.done:
        ap.error("several --root values tabulate earlier runs: pass --from too")
    roots = args.root or [Path(tempfile.mkdtemp(prefix="hindex-estimates-"))]
    rows: list[dict] = []
    loads: dict[str, tuple[float, float]] = {}  # sweep -> load average at its start and end
    for root in roots:
        for protocol in args.protocols.split(","):
            if args.done:
                if (root / protocol / "sweep.json").is_file():
                    rows += [{"run": root.name, **r} for r in rows_of(protocol, SWEEPS[protocol], root / protocol)
                             if r["status"] == "done"]  # fmt: skip
                continue
            folder, loads[protocol] = run_sweep(protocol, SWEEPS[protocol], root)
            rows += [{"run": root.name, **r} for r in rows_of(protocol, SWEEPS[protocol], folder)]
    held = [r for r in rows if r["within_30pct"]]
    timed = [r for r in rows if r["actual_over_predicted"] != ""]
    mem = [r for r in rows if r["mem_within_30pct"]]
    notes = [
        f"{len(held)} of {len(timed)} trials within {WITHIN:.0%} of their predicted wall time (actual / predicted "
        "per trial; the prediction is the sweep's own probe of this machine, made before the trials ran)",
        f"{len(mem)} of {len(timed)} trials within {WITHIN:.0%} of their predicted peak memory",
        *(f"run {run}: {sum(r['within_30pct'] for r in rows if r['run'] == run)} of "
          f"{sum(r['run'] == run for r in timed)} within {WITHIN:.0%} on wall time, "
          f"{sum(r['mem_within_30pct'] for r in rows if r['run'] == run)} on peak memory"
          for run in dict.fromkeys(r["run"] for r in rows) if len(roots) > 1),
        *(f"{name}: load average {a:.1f} at its start, {b:.1f} at its end (2 cores)" for name, (a, b) in loads.items()),
        "peak memory: predicted (probe resident size + frames + features + an iteration's buffers) against the "
        "trial's own measured peak (this process and its env workers, sampled every 0.5 s)",
        "phases: each phase's predicted > actual seconds (start, demos, bc, eval, rl, save, finish; the trial's "
        "DONE.json), where either is at least 0.05 s",
        "demo-feature cache: as found on disk (the estimate reads it: a trial whose demo features are cached is "
        "priced at reading its demo file alone)",
        "rrl runs at RANDOM WEIGHTS (the same compute as the official weights); the flags shrink each protocol to "
        "seconds, so these trials are not the protocols' records",
        f"HINDEX_DATA_DIR={os.environ.get('HINDEX_DATA_DIR', 'unset')}",
        *args.note,
    ]
    print(write_results("estimate_accuracy", rows, "Predicted against actual cost, a tiny sweep per protocol", notes))


# --- verify (was verify_operating.py) -------------------------------------------------------------

VERIFY_DOC = """\
How often `hindex-rl verify` reads `reproduced`: its operating characteristics per reference set.

For every published cell, by seeded simulation from the published mean and spread and the
protocol's evaluation noise (``hindex_rl.bench.operating``): the probability that a true
reproduction reads ``reproduced`` with 3, 5 and 10 seeds of ours, the largest probability that a
true difference of 15 points does (over those seed counts and both directions; TOST holds it at or
below 5%), and the seeds that would read ``reproduced`` were our mean exactly the published one.
Writes ``benchmarks/results/verify_operating.{csv,md}``; docs/benchmarks.md quotes the summary.

    python benchmarks/estimates.py verify                      # every set, 2000 sweeps per entry
    python benchmarks/estimates.py verify --sets cortexbench --reps 500
"""


def verify(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="estimates.py verify", description=VERIFY_DOC, formatter_class=argparse.RawTextHelpFormatter
    )
    ap.add_argument("--sets", nargs="+", default=list(REFERENCE_SETS), choices=list(REFERENCE_SETS))
    ap.add_argument("--reps", type=int, default=REPS, help="simulated sweeps per table entry")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--margin", type=float, default=MARGIN, help="equivalence margin, success points")
    ap.add_argument("--stem", default="verify_operating")
    args = ap.parse_args(argv)
    rows, notes = [], []
    for name in args.sets:
        need = {(r["task"], r["encoder"]): r["seeds_needed"] for r in seeds_at_published_means(name, args.margin)}
        cells = []
        for ref in load_references(name):
            c = cell_characteristics(ref, reps=args.reps, seed=args.seed, margin=args.margin)
            cells.append(c)
            n = need[(ref.task, ref.encoder)]
            rows.append({
                "reference": name,
                "task": ref.task,
                "encoder": ref.encoder,
                "published (sample sd)": f"{100 * ref.mean:.1f} ± {100 * ref.std:.1f} ({ref.n})",
                **{f"P(reproduced), {k} seeds": f"{100 * c[f'p_reproduced_{k}']:.1f}%" for k in SEEDS},
                f"P(reproduced), true shift {100 * SHIFT:g}": f"{100 * c['p_reproduced_shift']:.1f}%",
                "same, published seeds re-drawn": f"{100 * c['p_reproduced_shift_redrawn']:.1f}%",
                "seeds at the published mean": n if n is not None else f"> {MAX_SEEDS}",
            })  # fmt: skip
        s = summary(cells)
        reach = sum(v is not None for v in need.values())
        notes.append(
            f"{name} ({s['cells']} cells): mean P(reproduced) "
            + ", ".join(f"{100 * s[f'mean_{k}']:.1f}% at {k} seeds" for k in SEEDS)
            + f"; {s['cells_80']} cells at 80% or more with {SEEDS[-1]} seeds; the largest P(reproduced) under a "
            f"true shift of {100 * SHIFT:g} points {100 * s['max_shift']:.1f}% against the table as printed "
            f"({100 * s['max_shift_redrawn']:.1f}% with the published seeds re-drawn too, over 5% in "
            f"{s['cells_shift_redrawn_over_5']} cells); {reach} of {s['cells']} cells read reproduced with at most "
            f"{MAX_SEEDS} seeds exactly at the published mean"
        )
    notes += [
        f"{args.reps} simulated sweeps per entry, seed {args.seed}, margin ±{args.margin:g} points (Monte Carlo "
        f"standard error at most {50 / args.reps**0.5:.1f} points); the model and the rule: "
        "hindex_rl.bench.operating, hindex_rl.bench.references.verdict",
    ]
    md = write_results(args.stem, rows, "Operating characteristics of `hindex-rl verify`", notes)
    print(md)
    for n in notes:
        print(n)


COMMANDS = {"cost": cost, "verify": verify}


if __name__ == "__main__":
    subcommands(__doc__, COMMANDS)
