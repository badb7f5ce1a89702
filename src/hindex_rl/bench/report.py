"""Reports from run folders alone (no mujoco, no GPU): the paper's figures and the field's statistics.

``build_report(sweep_dir)`` (``hindex-rl report``) reads every RL run folder under the sweep
and writes, into ``--out`` (default ``SWEEP/report``):

- ``learning_curves.png``: eval success against env steps per task, mean over seeds with a
  95% bootstrap band (the paper's main figure);
- ``normalized_scores.png``: per task, each run's final return over the best final return of
  any run in that task, averaged over tasks per encoder (the paper's Figure 1);
- ``success_table.csv`` / ``.md``: ``task, encoder, n_seeds, success_mean, success_std``, a
  seed's score being its mean ``eval_success`` over its last 3 logged evaluations;
- ``adaptation.csv`` (and a section of ``REPORT.md``): each stage-2 adapter's column beside its
  base encoder's, with the difference (adapted minus base) and its t-interval over seeds;
- ``aggregates.csv``, ``aggregates.png``, ``performance_profiles.png``: IQM and optimality gap
  with stratified-bootstrap 95% CIs, and performance profiles (``rliable``, Agarwal et al. 2021);
- ``REPORT.md`` linking all of it, with machine, versions, commit, and a title that says so
  when any encoder ran with random weights.
"""

from __future__ import annotations

import csv
import json
import platform
from collections import Counter, defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hindex_repr.errors import RunDirError
from hindex_repr.figures import atomic_savefig, new_figure
from hindex_repr.hardware import machine_line
from hindex_repr.io import atomic_write_bytes, read_json
from hindex_repr.rundir import BACKGROUNDS, CONFIG, check_writable, read_eval

from ..features import USER_WEIGHTS
from ..protocols import STATISTICS
from .runs import LAST_K, SWEEP_FILE, RunRecord, check_cells, check_statistic_values, collect_runs

SELECTION_FLAG = 0.10
"""A cell whose ``best`` statistic exceeds its ``last3`` mean by more than this is flagged
("best-of-training selection")."""


def _order(runs: list[RunRecord]) -> tuple[list[str], list[str]]:
    tasks = list(dict.fromkeys(r.task for r in runs))
    encoders = list(dict.fromkeys(r.encoder for r in runs))
    return tasks, encoders


def generalization_table(runs: list[RunRecord]) -> list[dict[str, Any]]:
    """Per (task, encoder, scene): seeds, mean success and return in the training scene and in
    each unseen background, from the trials' ``eval/backgrounds.json``."""
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for r in runs:
        doc = read_eval(r.path, BACKGROUNDS)
        check_statistic_values(r.path, (doc or {}).get("scenes", []), source=f"eval/{BACKGROUNDS}")
        for s in (doc or {}).get("scenes", []):
            groups[(r.task, r.encoder, s["scene"])].append(s)
    return [
        {
            "task": t,
            "encoder": e,
            "scene": scene,
            "n_seeds": len(v),
            "success_mean": float(np.mean([s["success_rate"] for s in v])),
            "return_mean": float(np.mean([s["mean_return"] for s in v])),
        }
        for (t, e, scene), v in groups.items()
    ]


def success_table(runs: list[RunRecord]) -> list[dict[str, Any]]:
    """Rows ``task, encoder, statistic, n_seeds, seeds, success_mean, success_std, iqm`` (the
    protocol's statistic: mean, std over seeds with ddof=1 (None for one seed), interquartile mean
    over seeds) and, beside it, the unbiased ``final`` and ``last3`` means and ``best``, and
    ``selection_flag`` when best exceeds last3 by more than 10 points."""
    from scipy.stats import trim_mean

    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        groups[(r.task, r.encoder)].append(r)
    tasks, encoders = _order(runs)
    rows = []
    for t in tasks:
        for e in encoders:
            rs = groups.get((t, e))
            if not rs:
                continue
            scored = [r for r in rs if r.why_no_stat(r.statistic) is None]
            s = [r.score for r in scored]
            mean = {k: float(np.mean([r.stat(k) for r in rs])) for k in ("final", "last3", "best")}
            rows.append(
                {
                    "task": t,
                    "encoder": e,
                    "statistic": rs[0].statistic,
                    "n_seeds": len(s),
                    "seeds": " ".join(str(r.seed) for r in scored),
                    "success_mean": float(np.mean(s)) if s else None,
                    "success_std": float(np.std(s, ddof=1)) if len(s) > 1 else None,
                    "iqm": float(trim_mean(s, 0.25)) if s else None,
                    "no_statistic": "; ".join(dict.fromkeys(w for r in rs if (w := r.why_no_stat(r.statistic)))),
                    "final_mean": mean["final"],
                    "last3_mean": mean["last3"],
                    "best_mean": mean["best"],
                    "selection_flag": mean["best"] - mean["last3"] > SELECTION_FLAG,
                }
            )
    return rows


ADAPTATION_LEVEL = 0.95
"""Confidence level of the interval of an adapter's difference (adapted minus base)."""


def adaptation_table(runs: list[RunRecord], level: float = ADAPTATION_LEVEL) -> tuple[list[dict[str, Any]], list[str]]:
    """What each stage-2 adapter did: per task and adapted column (``vc1+adapter-door``), its seed
    scores and its base column's (``vc1``, the same encoder without the adapter) under the
    protocol's statistic, and the difference of their means (adapted minus base) with a ``level``
    t-interval over seeds: paired (``scipy.stats.ttest_rel``: the interval of the mean per-seed
    difference) when both columns ran the same seeds, else Welch's (``ttest_ind``, unequal
    variances); none with one seed a side. Returns (rows, notes on adapted columns with no base)."""
    import warnings

    from scipy import stats

    cells: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        if r.why_no_stat(r.statistic) is None:
            cells[(r.task, r.encoder)].append(r)
    rows, notes = [], []
    for (task, name), adapted in cells.items():
        if not adapted[0].adapter:
            continue
        base_name = adapted[0].base_encoder
        base = cells.get((task, base_name))
        if not base:
            notes.append(f"{task}/{name}: no {base_name} runs without the adapter here, so no difference is shown "
                         f"(add {base_name} to --encoders to set the two side by side)")  # fmt: skip
            continue
        if base[0].statistic != adapted[0].statistic:
            notes.append(f"{task}/{name}: scored by {adapted[0].statistic}, {base_name} by {base[0].statistic} "
                         "(other protocols): no difference is shown")  # fmt: skip
            continue
        a = {r.seed: r.score for r in sorted(adapted, key=lambda r: r.seed)}
        b = {r.seed: r.score for r in sorted(base, key=lambda r: r.seed)}
        av, bv = np.array(list(a.values())), np.array(list(b.values()))
        lo = hi = None
        if list(a) == list(b) and len(a) > 1:
            method = f"paired t over seeds {' '.join(map(str, a))}"
            with warnings.catch_warnings():  # identical differences: scipy's interval is [d, d], with a warning
                warnings.simplefilter("ignore", RuntimeWarning)
                ci = stats.ttest_rel(av, bv).confidence_interval(level)
        elif len(a) > 1 and len(b) > 1:
            method = "Welch t (the columns ran different seeds)"
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                ci = stats.ttest_ind(av, bv, equal_var=False).confidence_interval(level)
        else:
            method, ci = "one seed on a side: no interval", None
        if ci is not None:
            lo, hi = float(ci.low), float(ci.high)
        random = any(r.random_weights for r in adapted + base)
        rows.append({
            "task": task,
            "base": base_name,
            "adapted": name,
            "adapter": adapted[0].adapter.get("path"),
            "adapter_sha256": adapted[0].adapter.get("sha256"),
            "statistic": adapted[0].statistic,
            "base_seeds": " ".join(map(str, b)),
            "base_mean": float(bv.mean()),
            "base_std": float(bv.std(ddof=1)) if len(bv) > 1 else None,
            "adapted_seeds": " ".join(map(str, a)),
            "adapted_mean": float(av.mean()),
            "adapted_std": float(av.std(ddof=1)) if len(av) > 1 else None,
            "difference": float(av.mean() - bv.mean()),
            "ci_lo": lo,
            "ci_hi": hi,
            "ci_level": level,
            "method": method,
            "random_weights": random,
        })  # fmt: skip
    return rows, notes


def adaptation_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The report's section setting each adapted column beside its base, with the difference."""
    if not rows:
        return []

    def cell(mean: float, std: float | None, seeds: str) -> str:
        n = len(seeds.split())
        return f"{mean:.2f} ± {std:.2f} ({n})" if std is not None else f"{mean:.2f} (1 seed: no spread)"

    def pts(x: float) -> str:
        return f"{x:+.2f}"

    out = ["## What adaptation did (adapted minus base)", "",
           "Each stage-2 adapter's column beside the same encoder without it, same task and protocol statistic; "
           f"the difference of the means with its {100 * rows[0]['ci_level']:.0f}% t-interval over seeds (paired "
           "where the two columns ran the same seeds).", "",
           "| task | column | statistic | seeds | success (mean ± sd (n)) |", "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        rnd = " (RANDOM WEIGHTS)" if r["random_weights"] else ""
        sha = f", adapter sha256 {str(r['adapter_sha256'])[:12]}…" if r["adapter_sha256"] else ""
        ci = (f" [{100 * r['ci_level']:.0f}% CI {pts(r['ci_lo'])}, {pts(r['ci_hi'])}]" if r["ci_lo"] is not None
              else "")  # fmt: skip
        out += [
            f"| {r['task']} | {r['base']}{rnd} | {r['statistic']} | {r['base_seeds']} | "
            f"{cell(r['base_mean'], r['base_std'], r['base_seeds'])} |",
            f"| {r['task']} | {r['adapted']}{rnd}{sha} | {r['statistic']} | {r['adapted_seeds']} | "
            f"{cell(r['adapted_mean'], r['adapted_std'], r['adapted_seeds'])} |",
            f"| {r['task']} | **difference** ({r['adapted']} − {r['base']}) | {r['statistic']} | {r['method']} | "
            f"**{pts(r['difference'])}**{ci} |",
        ]
    return [*out, "", "Table: [adaptation.csv](adaptation.csv)", ""]


def normalized_scores(runs: list[RunRecord]) -> tuple[dict[str, dict[str, list[float]]], list[str]]:
    """encoder -> task -> per-seed final return / the best final return of any run in the task
    (the paper's normalisation), and notes on the tasks left out.

    A ratio to the best return means something only when the best is positive. In a task whose
    every final return is <= 0 (e.g. the door's hinge penalty when no run opens it) every anchor the
    sweep holds, the best run and the state reference alike, is <= 0, and the package ships no
    published returns to anchor on; a min-max rescaling would blow differences of noise (-4.8704 vs
    -4.8722) up to the whole 0-1 range. Such a task is left out of the normalised score and named.
    """
    finals: dict[str, list[float]] = defaultdict(list)
    for r in runs:
        finals[r.task].append(r.final_return)
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    left_out = {t: max(v) for t, v in finals.items() if not max(v) > 0}
    for r in runs:
        if r.task not in left_out:
            out[r.encoder][r.task].append(r.final_return / max(finals[r.task]))
    notes = [
        f"{t}: every final return is <= 0 (best {best:.4g}, worst {min(finals[t]):.4g}): no run, the state "
        "reference included, gives a positive anchor for the paper's ratio and a min-max rescaling would magnify "
        "noise, so the task is left out of the normalised score"
        for t, best in left_out.items()
    ]
    return out, notes


def bootstrap_ci(values: np.ndarray, *, reps: int = 2000, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean over the first axis (seeds)."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:  # one seed: no spread to resample, so no interval
        nan = np.full(values.shape[1:], np.nan) if values.ndim > 1 else float("nan")
        return nan, nan
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), (reps, len(values)))
    means = values[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2], axis=0)
    return lo, hi


def score_matrices(runs: list[RunRecord]) -> tuple[dict[str, np.ndarray], list[str], list[str]]:
    """encoder -> (n_seeds, n_tasks) matrix of seed scores, for encoders complete on every task
    with one seed count (what rliable's stratified bootstrap needs), and notes on the others."""
    tasks, encoders = _order(runs)
    by = defaultdict(dict)
    for r in runs:
        by[r.encoder].setdefault(r.task, {})[r.seed] = r.score
    mats, notes = {}, []
    for e in encoders:
        per_task = [by[e].get(t, {}) for t in tasks]
        counts = {len(p) for p in per_task}
        if 0 in counts or len(counts) != 1:
            notes.append(f"{e}: not in the aggregate statistics (seeds per task {[len(p) for p in per_task]})")
            continue
        if counts == {1}:
            notes.append(f"{e}: not in the aggregate statistics (one seed per task: no interval can be estimated)")
            continue
        mats[e] = np.array([[p[s] for s in sorted(p)] for p in per_task]).T
    return mats, tasks, notes


def aggregate_statistics(mats: dict[str, np.ndarray], *, reps: int = 2000, seed: int = 0) -> list[dict[str, Any]]:
    """IQM and optimality gap (gamma = 1) with stratified-bootstrap 95% CIs (rliable)."""
    from rliable import library as rly
    from rliable import metrics

    if not mats:
        return []

    def agg(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_optimality_gap(x)])

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch: random_state -> generator
        points, cis = rly.get_interval_estimates(mats, agg, reps=reps, random_state=np.random.RandomState(seed))
    return [
        {
            "encoder": e,
            "n_seeds": mats[e].shape[0],
            "n_tasks": mats[e].shape[1],
            "iqm": float(points[e][0]),
            "iqm_lo": float(cis[e][0, 0]),
            "iqm_hi": float(cis[e][1, 0]),
            "optimality_gap": float(points[e][1]),
            "og_lo": float(cis[e][0, 1]),
            "og_hi": float(cis[e][1, 1]),
        }
        for e in mats
    ]


# --- figures -------------------------------------------------------------------------------------


def plot_learning_curves(runs: list[RunRecord], path: Path, note: str = "") -> Path | None:

    tasks, encoders = _order(runs)
    if all(len(r.x) < 2 for r in runs):
        return None  # one evaluation per run: no curve
    bc = all(r.config.get("learner") == "bc" for r in runs)
    fig, axes = new_figure(1, len(tasks), figsize=(4.2 * len(tasks), 3.0 + 0.22 * len(encoders)), squeeze=False)
    handles = {}
    for ax, t in zip(axes[0], tasks, strict=True):
        for k, e in enumerate(encoders):
            rs = [r for r in runs if r.task == t and r.encoder == e]
            if not rs:
                continue
            n = min(len(r.x) for r in rs)
            x = rs[0].x[:n] if bc else rs[0].x[:n] / 1e6
            y = np.stack([100 * r.success[:n] for r in rs])
            lo, hi = bootstrap_ci(y)
            color = f"C{k}"
            (line,) = ax.plot(x, y.mean(0), color=color, marker="o" if n < 12 else None, ms=3)
            handles[e] = (line, len(rs))
            if len(rs) > 1:
                ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
        ax.set(title=t, xlabel="BC epochs" if bc else "env steps (M)", ylabel="eval success (%)", ylim=(-3, 103))
        ax.grid(alpha=0.3)
    fig.legend(
        [h for h, _ in handles.values()],
        [f"{_wrap(e, 60)} ({n} seeds)" for e, (_, n) in handles.items()],
        loc="lower center",
        ncol=min(3, len(handles)),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle(f"eval success, mean over seeds, shaded: 95% bootstrap CI (2+ seeds){note}", fontsize=9)
    fig.tight_layout(rect=(0, 0.08 + 0.05 * ((len(handles) - 1) // 3), 1, 1))
    atomic_savefig(fig, path, dpi=110)
    return path


def plot_normalized_scores(
    norm: dict[str, dict[str, list[float]]], path: Path, note: str = "", left_out: Sequence[str] = ()
) -> tuple[Path, list[dict]]:
    """The paper's Figure 1 from ``normalized_scores``; ``left_out``: the tasks it could not score
    (named in the title)."""

    rows = []
    if not norm:  # every task left out (normalized_scores says why): a figure that says so, not empty axes
        fig, ax = new_figure(figsize=(5.0, 2.2))
        ax.axis("off")
        ax.text(0.5, 0.5, f"no normalised score: no task has a positive best final return\n(see REPORT.md){note}",
                ha="center", va="center", fontsize=9)  # fmt: skip
        atomic_savefig(fig, path, dpi=110)
        return path, rows
    for e, per_task in norm.items():
        task_means = [float(np.nanmean(v)) for v in per_task.values()]
        rows.append({"encoder": e, "normalized_score": float(np.nanmean(task_means)), "n_tasks": len(task_means)})
    names = [r["encoder"] for r in rows]
    fig, ax = new_figure(figsize=(max(5.0, 1.2 + 1.1 * len(rows)), 3.6))
    ax.bar(range(len(rows)), [r["normalized_score"] for r in rows], color=[f"C{i}" for i in range(len(rows))])
    ax.set_xticks(range(len(rows)), [_wrap(n, 16) for n in names], fontsize=8)
    lowest = 0.0
    for i, per_task in enumerate(norm.values()):
        pts = [float(np.nanmean(v)) for v in per_task.values()]
        ax.scatter([i] * len(pts), pts, color="k", s=10, zorder=3)
        lowest = min([lowest, *[p for p in pts if np.isfinite(p)]])
    ax.set(
        xlabel="encoder",
        ylabel="normalised score",
        title=f"final return / best in task,\nmean over tasks (dots: tasks){note}"
        + (f"\nleft out, every final return <= 0: {', '.join(left_out)}" if left_out else ""),
        ylim=(lowest - 0.05, 1.05),
    )
    ax.title.set_fontsize(9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    return path, rows


def plot_aggregates(
    stats: list[dict], mats: dict[str, np.ndarray], path: Path, profile_path: Path, note: str = ""
) -> list[Path]:
    from rliable import library as rly

    if not stats:
        return []
    names = [_wrap(s["encoder"], 28) for s in stats]
    width = max(len(line) for n in names for line in n.split("\n"))
    fig, axes = new_figure(1, 2, figsize=(8 + 0.09 * width, 1.8 + 0.5 * len(stats)), squeeze=False)
    for ax, (key, lo, hi, title) in zip(
        axes[0],
        (("iqm", "iqm_lo", "iqm_hi", "IQM"), ("optimality_gap", "og_lo", "og_hi", "optimality gap")),
        strict=True,
    ):
        for i, s in enumerate(stats):
            ax.plot([s[lo], s[hi]], [i, i], color=f"C{i}", lw=6, alpha=0.6, solid_capstyle="butt")
            ax.plot([s[key]], [i], "k|", ms=14)
        ax.set_yticks(range(len(stats)), names, fontsize=8)
        ax.set(
            title=f"{title} of seed success\n(95% stratified bootstrap CI){note}",
            xlim=(-0.02, 1.02),
            ylim=(-0.6, len(stats) - 0.4),
            xlabel="success (fraction of evaluation episodes)",
        )
        ax.title.set_fontsize(9)
        ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    taus = np.linspace(0.0, 1.0, 51)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        profiles, cis = rly.create_performance_profile(mats, taus, reps=500)
    fig, ax = new_figure(figsize=(6, 3.8))
    seen: dict[bytes, str] = {}
    styles = ["-", "--", ":", "-."]
    for i, e in enumerate(mats):
        key = np.round(profiles[e], 6).tobytes()
        same = seen.setdefault(key, e)
        short = same if len(same) <= 18 else same[:17] + "…"
        label = _wrap(e, 28) + (f"\n(same curve as {short})" if same != e else "")
        ax.plot(taus, profiles[e], color=f"C{i}", ls=styles[i % 4], lw=2.2 - 0.3 * (i % 4), label=label)
        ax.fill_between(taus, cis[e][0], cis[e][1], color=f"C{i}", alpha=0.15, lw=0)
    ax.set(
        xlabel="success threshold tau",
        ylabel="fraction of runs with score > tau",
        title=f"performance profiles of seed success{note}",
        ylim=(-0.03, 1.03),
        xlim=(0, 1),
    )
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, profile_path, dpi=110)
    return [path, profile_path]


def _wrap(text: str, width: int) -> str:
    """``text`` broken onto lines of at most ``width`` characters (at ':', '.', '_', '-' where it can)."""
    import re

    parts = re.split(r"(?<=[:._\-/])", text)
    lines, cur = [], ""
    for p in parts:
        while len(p) > width:
            if cur:
                lines.append(cur)
                cur = ""
            lines.append(p[:width])
            p = p[width:]
        if len(cur) + len(p) > width and cur:
            lines.append(cur)
            cur = p
        else:
            cur += p
    lines.append(cur)
    return "\n".join(x for x in lines if x)


# --- the report ----------------------------------------------------------------------------------


def simulation_setups(runs: list[RunRecord]) -> list[dict[str, Any]]:
    """The distinct simulation setups of ``runs`` (``simcheck.setup_id``, and for pixel runs the
    render setup), with what each is and which runs used it; runs that recorded no fingerprint
    form one 'not recorded' setup."""
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in runs:
        key = (r.simulation.get("setup", "not recorded"), r.simulation.get("render_setup") or "")
        groups.setdefault(key, []).append(r)
    rows = []
    for (setup, render), members in groups.items():
        fp = members[0].simulation
        versions = ", ".join(f"{k} {v}" for k, v in (fp.get("versions") or {}).items() if v)
        rows.append({
            "setup": setup,
            "render_setup": render or "(state: no frames)",
            "verdict": fp.get("verdict", "not recorded"),
            "versions": versions or "not recorded",
            "sim": sim_label(fp),
            "gl": f"{(fp.get('gl') or {}).get('backend')} / {(fp.get('gl') or {}).get('renderer')}" if fp else "",
            "quality": fp.get("quality", "") if render else "",
            "runs": len(members),
            "cells": ", ".join(sorted({f"{m.task}/{m.encoder}" for m in members})),
        })  # fmt: skip
    return rows


def sim_label(fp: dict[str, Any]) -> str:
    """The simulator a fingerprint names: ``mujoco``, or ``warp (<device>)`` for MuJoCo Warp runs."""
    if not fp:
        return "not recorded"
    sim = fp.get("sim", "mujoco")
    return f"{sim} ({(fp.get('warp') or {}).get('device')})" if sim != "mujoco" else sim


def mixed_setups(setups: list[dict[str, Any]]) -> int:
    """How many simulators a table mixes: distinct setups, or distinct render setups among its
    pixel runs (state rows render nothing, so they never differ from pixel rows on that)."""
    sims = {s["setup"] for s in setups}
    renders = {s["render_setup"] for s in setups if not s["render_setup"].startswith("(state")}
    return max(len(sims), len(renders))


def cost_table(sweep: dict, sweep_dir: Path) -> list[dict[str, Any]]:
    """Each trial's predicted cost (sweep.json, from the probe) beside what it took."""
    rows = []
    for name, t in (sweep.get("trials") or {}).items():
        est = t.get("estimate")
        if not est or t.get("status") != "done" or t.get("skipped") or not t.get("wall_s"):
            continue
        folder = sweep_dir / name
        disk = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) / 2**20 if folder.is_dir() else 0.0
        rows.append({
            "trial": name,
            "predicted_wall_s": est["wall_s"],
            "actual_wall_s": round(t["wall_s"], 1),
            "actual_over_predicted": round(t["wall_s"] / est["wall_s"], 3) if est["wall_s"] else float("nan"),
            "predicted_peak_mem_mb": est["peak_mem_mb"],
            "actual_peak_mem_mb": t.get("peak_mem_mb", ""),
            "predicted_disk_mb": est["disk_mb"],
            "run_folder_mb": round(disk, 2),
            "largest_phase_miss": largest_phase_miss(est.get("phases") or {}, t.get("phases_s") or {}),
        })  # fmt: skip
    return rows


def largest_phase_miss(predicted: dict[str, float], actual: dict[str, float]) -> str:
    """The phase whose actual seconds (the trial's ``DONE.json``) differ most from its prediction,
    as ``eval 2.6 s predicted, 1.4 s taken``; empty where the trial recorded no phases (a run of an
    earlier version)."""
    if not actual:
        return ""
    phases = dict.fromkeys([*predicted, *actual])
    name = max(phases, key=lambda k: abs(actual.get(k, 0.0) - predicted.get(k, 0.0)))
    return f"{name} {predicted.get(name, 0.0):.1f} s predicted, {actual.get(name, 0.0):.1f} s taken"


def _write_csv(path: Path, rows: list[dict]) -> Path:
    import io

    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return atomic_write_bytes(path, buf.getvalue().encode())


def _num(v: float | None) -> str:
    return "–" if v is None else f"{v:.2f}"


def success_markdown(rows: list[dict]) -> str:
    """The success table as markdown: the protocol's statistic, mean +- std (seeds) per task and
    encoder (best per task in bold; one seed shows no spread), then the unbiased statistics."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    encoders = list(dict.fromkeys(r["encoder"] for r in rows))
    cell = {(r["task"], r["encoder"]): r for r in rows}
    lines = ["| task | " + " | ".join(encoders) + " |", "|---|" + "---|" * len(encoders)]
    for t in tasks:
        means = [cell[(t, e)]["success_mean"] for e in encoders if (t, e) in cell]
        best = max((m for m in means if m is not None), default=None)
        cells = []
        for e in encoders:
            r = cell.get((t, e))
            if r is None:
                cells.append("–")
                continue
            if r["success_mean"] is None:
                cells.append(f"– ({r['no_statistic']})")
                continue
            if r["success_std"] is None:
                text = f"{r['success_mean']:.2f} (1 seed: no spread)"
            else:
                text = f"{r['success_mean']:.2f} ± {r['success_std']:.2f} ({r['n_seeds']})"
            text = f"**{text}**" if r["success_mean"] == best else text
            cells.append(text + (" ⚑" if r["selection_flag"] else ""))
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    stats = sorted({r["statistic"] for r in rows})
    lines += [
        "",
        f"Statistic: {', '.join(STATISTICS.get(x, x) for x in stats)} (mean ± sample std over seeds, seed count).",
    ]
    if any(r["selection_flag"] for r in rows):
        lines.append(
            f"⚑ best-of-training selection: the highest success during training exceeds the last-{LAST_K} "
            f"mean by more than {100 * SELECTION_FLAG:.0f} points."
        )
    lines += ["", "| task | encoder | seeds | IQM over seeds | final | last-3 mean | best during training |"]
    lines += ["|---|---|---|---|---|---|---|"]
    lines += [
        f"| {r['task']} | {r['encoder']} | {r['seeds'] or '–'} | {_num(r['iqm'])} | {r['final_mean']:.2f} | "
        f"{r['last3_mean']:.2f} | {r['best_mean']:.2f}{' ⚑' if r['selection_flag'] else ''} |"
        for r in rows
    ]
    return "\n".join(lines) + "\n"


def build_report(
    sweep_dir: str | Path,
    out: str | Path | None = None,
    *,
    notes_out: list[str] | None = None,
    margin: float = 10.0,
) -> Path:
    """Write the report of every run folder under ``sweep_dir``; returns ``REPORT.md``'s path.

    With a ``sweep.json``, only the trials of its grid are read. Runs of one cell made with
    different settings are refused (``check_cells``). ``notes_out`` receives the notes (run folders
    left out and why) so a CLI can print them. ``margin``: the equivalence margin, in success
    points, of the comparison with the published numbers (``references.against_published``)."""

    from .references import against_published, changed_settings

    sweep_dir = Path(sweep_dir)
    out = Path(out) if out is not None else sweep_dir / "report"
    check_writable(out, flag="--out")  # one line in seconds, not an OSError after the figures
    sweep = read_json(sweep_dir / SWEEP_FILE, what="sweep file") if (sweep_dir / SWEEP_FILE).is_file() else {}
    trials = set(sweep["trials"]) if sweep.get("trials") else None
    runs, notes = collect_runs(sweep_dir, trials)
    if notes_out is not None:
        notes_out.extend(notes)
    if not runs:
        raise RunDirError(
            f"no finished RL run folders under {sweep_dir}; run `hindex-rl sweep ... --out {sweep_dir}` first"
        )
    check_cells(runs)
    out.mkdir(parents=True, exist_ok=True)
    table = success_table(runs)
    _write_csv(out / "success_table.csv", table)
    atomic_write_bytes(out / "success_table.md", success_markdown(table).encode())
    labels = {r.encoder: r.weights for r in runs}
    random_encoders = sorted(e for e, w in labels.items() if w == "RANDOM WEIGHTS")
    undeclared = sorted(e for e, w in labels.items() if w.startswith("user encoder"))
    note = f"\nRANDOM WEIGHTS: {', '.join(random_encoders)}" if random_encoders else ""
    curves = plot_learning_curves(runs, out / "learning_curves.png", note)
    norm, norm_notes = normalized_scores(runs)
    notes += norm_notes
    unnormalised = [t for t in dict.fromkeys(r.task for r in runs) if not any(t in pt for pt in norm.values())]
    norm_png, norm_rows = plot_normalized_scores(norm, out / "normalized_scores.png", note, unnormalised)
    _write_csv(out / "normalized_scores.csv", norm_rows)
    unscored: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for r in runs:
        if r.why_no_stat(r.statistic):
            unscored[(r.task, r.encoder)].append(r)
    for (t, e), rs in unscored.items():
        n = sum(r.task == t and r.encoder == e for r in runs)
        notes.append(f"{t}/{e}: {rs[0].why_no_stat(rs[0].statistic)} in {len(rs)} of {n} runs, so the protocol's "
                     f"statistic ({STATISTICS.get(rs[0].statistic, rs[0].statistic)}) has no value there: those runs "
                     "show none in the success table and stay out of the aggregate statistics")  # fmt: skip
    mats, _, agg_notes = score_matrices([r for r in runs if not r.why_no_stat(r.statistic)])
    stats = aggregate_statistics(mats)
    _write_csv(out / "aggregates.csv", stats)
    agg_pngs = plot_aggregates(stats, mats, out / "aggregates.png", out / "performance_profiles.png", note)
    adaptation, adaptation_notes = adaptation_table(runs)
    notes += adaptation_notes
    if adaptation:
        _write_csv(out / "adaptation.csv", adaptation)
    published = against_published(runs, sweep.get("protocol") or runs[0].config.get("protocol"), margin=margin)
    if published.rows:
        _write_csv(out / "against_published.csv", published.rows)
    if published.suites:
        suites = []
        for e, s_ in published.suites.items():
            row: dict[str, Any] = {"encoder": e}
            for k, v in s_.items():
                row |= {f"{k}_lo": v[0], f"{k}_hi": v[1]} if isinstance(v, tuple) else {k: v}
            suites.append(row)
        _write_csv(out / "against_published_suites.csv", suites)

    lib = sweep.get("library") or json.loads((runs[0].path / CONFIG).read_text()).get("library", {})
    title = "# Benchmark report" + (" — RANDOM-WEIGHT ENCODERS, NOT A RESULT" if random_encoders else "")
    md = [title, ""]
    if random_encoders:
        md += [f"**{', '.join(random_encoders)} ran with random weights (not pretrained).** Their rows "
               "measure the pipeline, not the representation.", ""]  # fmt: skip
    user = {r.encoder: r.weights_file for r in runs if r.weights == USER_WEIGHTS}
    if user:
        shown = "; ".join(f"{e} (`{Path(str(w.get('path'))).name}`, sha256 {str(w.get('sha256'))[:12]}…)"
                          for e, w in user.items())  # fmt: skip
        md += [f"**User weights: {shown}.** A `--weights FILE` whose sha256 is not the registry's official "
               "checkpoint for the encoder: its rows measure that file, not the encoder's published weights, and "
               "are never compared with the published numbers.", ""]  # fmt: skip
    if undeclared:
        md += [f"{', '.join(undeclared)}: user encoder, pretraining not declared (its factory sets no "
               "`pretrained` attribute; see docs/sweeps.md).", ""]  # fmt: skip
    protocol = sweep.get("protocol") or runs[0].config.get("protocol") or "?"
    md += [
        f"- sweep: `{sweep_dir}`; protocol: {protocol}; runs: {len(runs)} ({sum(r.done for r in runs)} finished)",
        f"- trials ran on: {'; '.join(f'{m} ({n} runs)' for m, n in Counter(r.machine for r in runs).items())}",
        f"- report made on: {machine_line()}, {platform.platform()}",
        f"- hindex {lib.get('hindex_version')}, commit {lib.get('git_commit') or 'unknown (not a git checkout)'}, "
        f"torch {lib.get('torch')}, python {lib.get('python')}, "
        + ", ".join(f"{k} {v}" for k, v in (lib.get("packages") or {}).items() if v and k in ("mujoco", "openvino")),
        f"- seed score: {STATISTICS.get(runs[0].statistic, runs[0].statistic)} (the protocol's statistic)",
    ]
    changed, changed_runs = changed_settings(runs, protocol)
    if changed:
        shown = ", ".join(changed[:10]) + (f" and {len(changed) - 10} more" if len(changed) > 10 else "")
        md.append(f"- ⚠ **{len(changed_runs)} of {len(runs)} runs changed protocol {protocol}'s settings**, so "
                  f"their numbers are not its record: {shown}")  # fmt: skip
    for enc, why in (sweep.get("skipped_encoders") or {}).items():
        md.append(f"- skipped {enc}: {why}")
    for enc, why in (sweep.get("failed_encoders") or {}).items():
        md.append(f"- failed {enc}: {why}")
    md += [f"- {n}" for n in notes + agg_notes]
    setups = simulation_setups(runs)
    if mixed_setups(setups) > 1:
        sims = sorted({r["sim"] for r in setups})
        named = f" ({', '.join(sims)})" if len(sims) > 1 else ""
        md.append(f"- ⚠ **this table mixes {mixed_setups(setups)} simulation setups{named}** (see Simulation below): "
                  "cells run on different simulators or renderers may not be comparable")  # fmt: skip
    drifted = sum(s_["runs"] for s_ in setups if s_["verdict"] == "drifted")
    if drifted:
        md.append(f"- ⚠ {drifted} runs ran on a simulator that drifted from the library's reference setup")
    md += ["", "## Success", "", success_markdown(table), "Table: [success_table.csv](success_table.csv)", ""]
    md += adaptation_markdown(adaptation)
    md += published.markdown()
    if curves:
        md += ["## Learning curves", "", "![learning curves](learning_curves.png)", ""]
    md += ["## Normalised score (the paper's Figure 1)", "", f"![normalised scores]({norm_png.name})", ""]
    md += ["| encoder | normalised score | tasks |", "|---|---|---|"]
    md += [f"| {r['encoder']} | {r['normalized_score']:.3f} | {r['n_tasks']} |" for r in norm_rows]
    if stats:
        md += ["", "## Aggregate statistics (rliable)", ""]
        md += ["| encoder | IQM [95% CI] | optimality gap [95% CI] | seeds x tasks |", "|---|---|---|---|"]
        md += [
            f"| {s['encoder']} | {s['iqm']:.3f} [{s['iqm_lo']:.3f}, {s['iqm_hi']:.3f}] | {s['optimality_gap']:.3f} "
            f"[{s['og_lo']:.3f}, {s['og_hi']:.3f}] | {s['n_seeds']} x {s['n_tasks']} |"
            for s in stats
        ]
        md += [""] + [f"![{p.stem}]({p.name})" for p in agg_pngs]
    gen = generalization_table(runs)
    if gen:
        _write_csv(out / "generalization.csv", gen)
        md += ["", "## Visual generalisation (unseen table and floor textures)", ""]
        md += ["| task | encoder | scene | success | return | seeds |", "|---|---|---|---|---|---|"]
        md += [
            f"| {g['task']} | {g['encoder']} | {g['scene']} | {g['success_mean']:.2f} | {g['return_mean']:.1f} | "
            f"{g['n_seeds']} |"
            for g in gen
        ]
    md += [
        "",
        "## Simulation",
        "",
        "Each run's simulation fingerprint (`hindex-rl simcheck`): versions, GL renderer, "
        "render quality and the verdict of its replay and render checks against the library's reference.",
        "",
    ]
    md += [
        "| setup | simulator | verdict | versions | GL backend / renderer | quality | runs | cells |",
        "|---|---|---|---|---|---|---|---|",
    ]
    md += [f"| {r['setup']} | {r['sim']} | {r['verdict']} | {r['versions']} | {r['gl']} | {r['quality']} | "
           f"{r['runs']} | {r['cells']} |" for r in setups]  # fmt: skip
    cost = cost_table(sweep, sweep_dir)
    if cost:
        _write_csv(out / "cost.csv", cost)
        ratios = np.array([c["actual_over_predicted"] for c in cost], float)
        within = int(np.sum(np.abs(ratios - 1) <= 0.3))
        md += ["", "## Cost: predicted before launch vs actual", "",
               f"Predicted by the probe at the sweep's start (`sweep --dry-run` prints the same): {within} of "
               f"{len(cost)} trials within 30 % of their wall time; actual / predicted median "
               f"{np.median(ratios):.2f} (range {ratios.min():.2f}-{ratios.max():.2f}).", "",
               "Predicted disk includes a new demo-feature cache entry (under `$HINDEX_HOME/features`, not the run "
               "folder).", "",
               "| trial | predicted wall (s) | actual wall (s) | actual / predicted | largest phase miss | "
               "predicted disk (MB) | run folder (MB) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        md += [f"| {c['trial']} | {c['predicted_wall_s']:.0f} | {c['actual_wall_s']:.0f} | "
               f"{c['actual_over_predicted']:.2f} | {c['largest_phase_miss'] or '–'} | {c['predicted_disk_mb']:.1f} | "
               f"{c['run_folder_mb']:.1f} |" for c in cost]  # fmt: skip
    report = atomic_write_bytes(out / "REPORT.md", ("\n".join(md) + "\n").encode())
    return report
