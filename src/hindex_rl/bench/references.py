"""Published numbers (package data, ``published/``) held against a sweep's, with a verdict per cell.

Three reference sets, each with the protocol and statistic it was published under:

- ``hindex-paper``: the H-InDex paper's success table (12 tasks x 5 encoders, seeds 0-2, final
  evaluation at each task's env-step budget) -> protocol ``hindex``;
- ``cortexbench``: the VC-1 model card's CortexBench Adroit score (mean of pen and relocate,
  highest evaluation success during BC training, seeds 100/200/300) -> protocol ``cortexbench``;
- ``rrl-logs``: RRL's committed per-seed training-rollout success at the last iteration
  (ResNet-34, seeds 10-12) -> protocol ``rrl``.

A cell is compared only when the sweep ran the reference's protocol, and only with the runs that
are that protocol's record (``departures``): finished, with pretrained weights, and with every
setting that changes the number at the protocol's value (a smoke run's ``--iterations 1`` or
``--demo-steps 6`` is left out, and named). Then: the published mean +- std (n)
beside the measured mean +- std (n) under the same statistic, a Welch t-test from the summary
statistics (``scipy.stats.ttest_ind_from_stats``) and a verdict: ``agrees`` (p >= 0.05),
``below`` / ``above`` (p < 0.05), or ``too few seeds to tell`` (fewer than 2 on either side).
Published stds are taken as sample stds over seeds (the sources do not say which).
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from dataclasses import dataclass, field
from importlib import resources
from typing import TYPE_CHECKING, Any

import numpy as np

from hindex_repr.cli_app import one_line
from hindex_repr.errors import ConfigError, HindexError

if TYPE_CHECKING:
    from .runs import RunRecord

ALPHA = 0.05
"""Significance level of the Welch test behind ``below`` / ``above``."""


@dataclass(frozen=True)
class ReferenceSet:
    """One published table: its file, protocol, statistic and citation."""

    name: str
    file: str
    protocol: str
    statistic: str
    source: str
    encoders: dict[str, str] = field(default_factory=dict)
    """Published encoder id -> this library's encoder name, where they differ."""


REFERENCE_SETS: dict[str, ReferenceSet] = {
    s.name: s
    for s in (
        ReferenceSet(
            "hindex-paper",
            "hindex_paper_success.csv",
            "hindex",
            "final",
            "H-InDex paper (Ze et al., NeurIPS 2023), appendix table 'Success rates for main experiments'",
        ),
        ReferenceSet(
            "cortexbench",
            "cortexbench_adroit.csv",
            "cortexbench",
            "best",
            "facebookresearch/eai-vc MODEL_CARD.md (CortexBench Adroit column)",
            encoders={"vc1_vitb": "vc1"},
        ),
        ReferenceSet(
            "rrl-logs",
            "rrl_logs_final_success.csv",
            "rrl",
            "train_rollouts",
            "facebookresearch/RRL experiment_logs/RRL/*/logs/log.csv (success_rate at the last iteration)",
            encoders={"rrl": "rrl34"},
        ),
    )
}


@dataclass(frozen=True)
class Reference:
    """One published cell, as fractions (0-1)."""

    reference: str
    task: str
    """A task name, or ``adroit`` for CortexBench's suite score (mean of pen and relocate)."""
    encoder: str
    mean: float
    std: float
    n: int
    statistic: str
    protocol: str


def _rows(name: str) -> list[dict[str, str]]:
    text = resources.files("hindex_rl.bench").joinpath("published", name).read_text()
    return list(csv.DictReader(io.StringIO(text)))


def load_references(name: str) -> list[Reference]:
    """The published cells of reference set ``name`` (``ConfigError`` for an unknown name)."""
    if name not in REFERENCE_SETS:
        raise ConfigError(f"unknown reference {name!r}; use one of {', '.join(REFERENCE_SETS)}")
    rs = REFERENCE_SETS[name]
    rows = _rows(rs.file)
    enc = rs.encoders
    out: list[Reference] = []
    if name == "rrl-logs":  # per-seed rows: mean and sample std over seeds
        seeds: dict[tuple[str, str], list[float]] = defaultdict(list)
        for r in rows:
            seeds[(r["task"], enc.get(r["encoder"], r["encoder"]))].append(float(r["success_pct"]) / 100)
        for (task, e), v in seeds.items():
            std = float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
            out.append(Reference(name, task, e, float(np.mean(v)), std, len(v), rs.statistic, rs.protocol))
        return out
    for r in rows:
        out.append(
            Reference(
                name,
                r.get("task") or "adroit",
                enc.get(r.get("encoder") or r["encoder_id"], r.get("encoder") or r["encoder_id"]),
                float(r["success_mean_pct"]) / 100,
                float(r["success_std_pct"]) / 100,
                int(r["n_seeds"]),
                rs.statistic,
                rs.protocol,
            )
        )
    return out


def welch(m1: float, s1: float, n1: int, m2: float, s2: float, n2: int) -> float:
    """Two-sided Welch t-test p-value from summary statistics (1.0 / 0.0 when both stds are 0)."""
    from scipy.stats import ttest_ind_from_stats

    if s1 == 0 and s2 == 0:
        return 1.0 if np.isclose(m1, m2) else 0.0
    return float(ttest_ind_from_stats(m1, s1, n1, m2, s2, n2, equal_var=False).pvalue)


def verdict(measured: list[float], ref: Reference) -> dict[str, Any]:
    """One comparison row: published and measured mean / std / n, the Welch p-value and the verdict."""
    n = len(measured)
    m = float(np.mean(measured))
    s = float(np.std(measured, ddof=1)) if n > 1 else float("nan")
    row = {
        "task": ref.task,
        "encoder": ref.encoder,
        "statistic": ref.statistic,
        "published_mean": ref.mean,
        "published_std": ref.std,
        "published_n": ref.n,
        "measured_mean": m,
        "measured_std": s,
        "measured_n": n,
        "p_value": None,
        "verdict": "too few seeds to tell",
    }
    if n >= 2 and ref.n >= 2:
        p = welch(m, s, n, ref.mean, ref.std, ref.n)
        row["p_value"] = p
        row["verdict"] = "agrees" if p >= ALPHA else ("below" if m < ref.mean else "above")
    return row


NOT_PROTOCOL = frozenset({"seed", "workers", "env_groups", "device", "strict_sim", "extra", "weights", "adapter",
                          "encoder_backend", "precision", "bf16", "protocol"})  # fmt: skip
"""Config keys a run may set its own way and still be its protocol's record: the seed, how it is
executed (workers, pipeline, device, inference backend and precision, drift policy, notes) and
what is being benchmarked (the encoder's weights and adapter; random weights are refused by their
label instead)."""


def departures(config: dict[str, Any], protocol: str) -> dict[str, tuple[Any, Any]]:
    """``{field: (the run's value, the protocol's value)}`` for every setting of a run's (upgraded)
    ``config.json`` config that differs from what ``hindex-rl sweep --protocol`` runs for its task,
    observation and seed, both resolved (task defaults filled in); ``NOT_PROTOCOL`` keys aside."""
    from ..config import TrainConfig, obs_encoder
    from .sweep import trial_config

    ran = TrainConfig.from_json(config).resolved().to_json()
    encoder = obs_encoder(config["obs"]) or "state"
    want = trial_config(TrainConfig(), config["task"], encoder, int(config["seed"]), protocol=protocol)
    want_d = want.resolved().to_json()
    return {k: (v, want_d[k]) for k, v in ran.items() if k not in NOT_PROTOCOL and want_d.get(k) != v}


def why_not_of_record(run: RunRecord, protocol: str) -> str | None:
    """None when ``run`` is ``protocol``'s record (compared with published numbers), else why not."""
    if not run.done:
        return "unfinished"
    if run.random_weights:
        return "RANDOM WEIGHTS"
    try:
        diff = departures(run.config, protocol)
    except HindexError as exc:  # e.g. a task or encoder this installation does not have
        return f"its settings cannot be checked here ({one_line(exc)})"
    if diff:
        shown = ", ".join(f"{k} {_short(a)} (protocol: {_short(b)})" for k, (a, b) in sorted(diff.items()))
        return f"settings differ from protocol {protocol}: {shown}"
    return None


def changed_settings(runs: list[RunRecord], protocol: str | None) -> tuple[list[str], list[str]]:
    """(``"field value (protocol: value)"`` once per distinct departure from a registered
    ``protocol``, the names of the runs with any) over ``runs`` (``departures``): what a report
    states above its tables, since a number made so is not the protocol's. Empty for an
    unregistered protocol; runs that cannot be checked here are passed over."""
    from ..protocols import list_protocols

    if protocol not in list_protocols():
        return [], []
    seen: dict[str, None] = {}
    names = []
    for run in runs:
        try:
            diff = departures(run.config, protocol)
        except HindexError:
            continue
        names += [run.path.name] if diff else []
        for k, (a, b) in sorted(diff.items()):
            seen[f"{k} {_short(a)} (protocol: {_short(b)})"] = None
    return list(seen), names


def _short(v: Any) -> str:
    return ",".join(map(str, v)) if isinstance(v, list | tuple) else str(v)


def measured_cells(runs: list[RunRecord], statistic: str) -> dict[tuple[str, str], list[float]]:
    """(task, encoder) -> per-seed scores under ``statistic``; plus ``("adroit", encoder)``: the
    per-seed mean over pen and relocate (CortexBench's suite score), for seeds that ran both."""
    cells: dict[tuple[str, str], list[float]] = defaultdict(list)
    per_seed: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
    for r in runs:
        v = r.stat(statistic)
        cells[(r.task, r.encoder)].append(v)
        per_seed[(r.encoder, r.seed)][r.task] = v
    for (e, _), by_task in sorted(per_seed.items()):
        if {"pen", "relocate"} <= set(by_task):
            cells[("adroit", e)].append((by_task["pen"] + by_task["relocate"]) / 2)
    return dict(cells)


@dataclass
class Comparison:
    """The 'Against the published numbers' rows of one sweep (and references listed as context)."""

    reference: str | None
    rows: list[dict[str, Any]]
    context: list[str]
    left_out: dict[str, str] = field(default_factory=dict)
    """Run folder name -> why it is not the protocol's record (and so not compared)."""

    @property
    def exit_code(self) -> int:
        """0 when every compared cell agrees, 1 otherwise (``hindex-rl verify``)."""
        return 0 if self.rows and all(r["verdict"] == "agrees" for r in self.rows) else 1

    def table(self) -> list[str]:
        head = "| task | encoder | statistic | published | measured | Welch p | verdict |"
        lines = [head, "|---|---|---|---|---|---|---|"]
        for r in self.rows:
            ms = "–" if np.isnan(r["measured_std"]) else f"{100 * r['measured_std']:.1f}"
            p = "–" if r["p_value"] is None else f"{r['p_value']:.3f}"
            lines.append(
                f"| {r['task']} | {r['encoder']} | {r['statistic']} | {100 * r['published_mean']:.1f} ± "
                f"{100 * r['published_std']:.1f} ({r['published_n']}) | {100 * r['measured_mean']:.1f} ± {ms} "
                f"({r['measured_n']}) | {p} | {r['verdict']} |"
            )
        return lines

    def markdown(self) -> list[str]:
        if not self.rows and not self.context:
            return []
        md = ["## Against the published numbers", ""]
        if self.rows:
            rs = REFERENCE_SETS[self.reference]  # type: ignore[index]
            md += [f"Reference: {rs.name} ({rs.source}); success in %, mean ± sample std (seeds).", ""]
            md += [*self.table(), ""]
        md += [f"- {c}" for c in self.context]
        return md + ([""] if self.context else [])


def against_published(runs: list[RunRecord], protocol: str | None, against: str | None = None) -> Comparison:
    """Compare ``runs`` (one sweep, made under ``protocol``) with the reference set ``against``
    (default: the one whose protocol is ``protocol``), using only the runs that are the protocol's
    record (``why_not_of_record``; the others are in ``left_out`` and named as context). A
    reference of another protocol is never compared; it is named as context ("different
    protocol") when it has cells for these runs."""
    if against is not None:
        load_references(against)  # an unknown name raises the one-line error
    rows: list[dict[str, Any]] = []
    context: list[str] = []
    left_out: dict[str, str] = {}
    used = None
    for name, rs in REFERENCE_SETS.items():
        refs = load_references(name)
        cells = measured_cells(runs, rs.statistic)
        shared = [r for r in refs if (r.task, r.encoder) in cells]
        if rs.protocol == protocol and against in (None, name):
            used = name
            wanted = {(r.task, r.encoder) for r in shared}
            suite = {r.encoder for r in shared if r.task == "adroit"}  # scored from pen and relocate
            for run in runs:
                if (run.task, run.encoder) in wanted or (run.encoder in suite and run.task in ("pen", "relocate")):
                    why = why_not_of_record(run, protocol)
                    if why:
                        left_out[run.path.name] = why
            kept = [run for run in runs if run.path.name not in left_out]
            cells = measured_cells(kept, rs.statistic)
            rows += [verdict(cells[(r.task, r.encoder)], r) for r in shared if (r.task, r.encoder) in cells]
            for why, names in _group(left_out).items():
                context.append(f"not compared, not {protocol}'s record ({why}): {', '.join(names)}")
        elif shared and (against is None or against == name):
            cells_text = ", ".join(sorted({f"{r.task}/{r.encoder}" for r in shared})[:6])
            context.append(
                f"{name} ({rs.protocol} protocol, {rs.statistic}) has {cells_text}: this sweep ran {protocol!r}, "
                "different protocol, not compared"
            )
    return Comparison(used, rows, context, left_out)


def _group(left_out: dict[str, str]) -> dict[str, list[str]]:
    """Reason -> the run names it applies to (at most 6 named, then a count)."""
    by: dict[str, list[str]] = defaultdict(list)
    for name, why in sorted(left_out.items()):
        by[why].append(name)
    return {why: names[:6] + ([f"and {len(names) - 6} more"] if len(names) > 6 else []) for why, names in by.items()}
