"""The benchmark runner: encoders x tasks x seeds, each trial a run folder of the house contract.

``run_sweep(SweepConfig(...))`` (``hindex-rl sweep``) enumerates the trials
``{task}__{encoder}__s{seed}`` with the registry's per-task defaults (overridable with every
``train`` flag), skips trials whose ``DONE.json`` exists, resumes interrupted ones, and records
``sweep.json`` (grid, protocol, overrides, library versions and commit, skipped encoders with
their reasons, and each trial's status). Encoders whose official weights cannot be obtained are
skipped with the reason, unless ``allow_random_weights`` (smoke runs), which labels them.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from hindex_repr.cli_app import one_line
from hindex_repr.errors import (
    AdapterMismatchError,
    ConfigError,
    DataError,
    HindexError,
    RunDirError,
    UnknownEncoderError,
)
from hindex_repr.external import is_external
from hindex_repr.hardware import check_device
from hindex_repr.io import atomic_write_json, hindex_home, read_json
from hindex_repr.load import check_encoder_name as check
from hindex_repr.load import has_task_weights, load_encoder
from hindex_repr.names import parse_encoder_name
from hindex_repr.rundir import (
    BACKGROUNDS,
    CHECKPOINT,
    CONFIG,
    DONE,
    check_writable,
    config_changes,
    folder_lock,
    library_info,
    read_eval,
    read_metrics,
    write_eval,
)

from ..config import EncoderConfig, TrainConfig, execution_keys, obs_encoder, obs_setting
from ..protocols import explicit_fields, get_protocol
from .columns import ADAPTER_FILE, ADAPTER_MARK, Column, check_column, parse_column
from .folders import SWEEP_FILE, trial_name

log = logging.getLogger("hindex_rl.sweep")
GRID_KEYS = ("task", "obs", "seed", "learner", "protocol")
"""TrainConfig fields a sweep sets per trial (from --tasks, --encoders, --seeds, --protocol)."""
SAME_TRIAL_KEYS = frozenset({"iterations"})
"""Settings in which a finished trial may differ from the sweep's and still count as its trial
(more iterations resume it), beside the execution settings that do not change what it computes
beyond float rounding (``execution_keys``: not the worker layout under EMA-BN)."""
SWEEP_FORMAT = "hindex.sweep/1"


@dataclass
class SweepTrainConfig(TrainConfig):
    """``TrainConfig`` as a sweep takes it: the fields the grid sets per trial are not flags."""

    task: Annotated[str, tyro.conf.Suppress] = "door"
    obs: Annotated[str, tyro.conf.Suppress] = "state"
    seed: Annotated[int, tyro.conf.Suppress] = 0
    learner: Annotated[Literal["dapg", "bc"], tyro.conf.Suppress] = "dapg"


EXAMPLES = {"tasks": "--tasks door,hammer", "seeds": "--seeds 0,1,2", "encoders": "--encoders state,rrl"}
"""A valid value of each grid flag, for the errors that refuse an empty one."""


@dataclass
class SweepConfig:
    """Encoders x tasks x seeds, one run folder per trial, on a local process pool or Ray."""

    encoders: tuple[str, ...] = ("state",)
    """Encoders (comma- or space-separated): 'state' (the privileged-state reference), zoo names,
    timm:<model> or package.module:factory; ENCODER+adapter:FILE runs an encoder with a stage-2
    adapter as its own column (vc1,vc1+adapter:door.safetensors: the report sets the two side by
    side with their difference)."""
    tasks: tuple[str, ...] = ()
    """Tasks or suite names (comma- or space-separated), e.g. door,hammer or adroit (default: the
    protocol's published tasks, else door)."""
    seeds: tuple[str, ...] = ()
    """Seeds (comma- or space-separated integers; default: the protocol's published seeds, else 0)."""
    protocol: str = "dapg"
    """A protocol of record (hindex_rl.protocols; docs/sweeps.md): 'dapg' and 'bc' (the general
    learners), 'hindex' (the paper's DAPG runs), 'cortexbench' (VC-1's Adroit BC protocol), 'rrl'
    (RRL's logged runs), 'quick' (the main job's small BC protocol)."""
    overwrite: bool = False
    """Re-run (deleting them first) trials whose folders hold a run made with other settings;
    without it such a sweep is refused with the differences named."""
    backend: Literal["local", "ray"] = "local"
    """'local' (this machine: trials one after another, or --parallel processes) or 'ray'."""
    parallel: int = 1
    """Trials run at once with the local backend (each in its own process when > 1)."""
    ray_address: str | None = None
    """Ray cluster to join (default: $RAY_ADDRESS, else a local Ray instance)."""
    trial_cpus: float = 1.0
    """CPUs each Ray trial asks for."""
    trial_gpus: float = 0.0
    """GPUs each Ray trial asks for."""
    eval_backgrounds: int = 0
    """After training, also evaluate every trial in this many unseen scenes (seeded table and
    floor textures; the paper's visual-generalisation test); the report gets a table."""
    allow_random_weights: bool = False
    """Run encoders whose official weights are missing with random weights (smoke runs; every
    output says RANDOM WEIGHTS) instead of skipping them."""
    estimate: bool = True
    """Probe this machine first (seconds per trial layout) to predict each trial's wall time, peak
    memory and disk: printed, kept in sweep.json, used for the ETA and set beside the actual
    cost in the report."""
    force: bool = False
    """Start a sweep predicted to run for more than a week (refused before launch otherwise); what
    cannot fit this machine's memory or disk is refused either way."""
    train: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=SweepTrainConfig)
    """Settings of every trial (the same flags as `hindex-rl train`; task, obs and seed come from the grid)."""
    overrides: Annotated[tuple[str, ...] | None, tyro.conf.Suppress] = None
    """The ``train`` fields the user gave explicitly: each keeps its value over the protocol's,
    whatever it is (the command line fills it from the flags typed). None: the fields of ``train``
    that differ from ``TrainConfig``'s defaults (for callers that cannot say which were given)."""

    def explicit(self) -> frozenset[str]:
        """The ``train`` fields that win over the protocol (``overrides``, validated)."""
        return explicit_fields(self.train, self.overrides)

    def replaced(self) -> dict[str, dict[str, Any]]:
        """``{field: {"value": the trials' value, "protocol": the protocol's values it replaced}}`` over
        the grid's tasks and encoders: every setting in which a trial departs from the protocol's
        record (``departures``, the report's rule too), what ``sweep.json`` records and the sweep
        states in one line."""
        tasks, encoders, seeds = self.grid()
        out: dict[str, dict[str, Any]] = {}
        for t in tasks:
            for e in encoders:
                trial = trial_config(self.train, t, e, seeds[0], None, self.protocol, self.overrides)
                for k, (mine, theirs) in departures(trial, self.protocol).items():
                    row = out.setdefault(k, {"value": _jsonable(mine), "protocol": []})
                    if _jsonable(theirs) not in row["protocol"]:
                        row["protocol"].append(_jsonable(theirs))
        return out

    def replaced_line(self) -> str | None:
        """One line naming the protocol values the user's flags replaced, or None."""
        rows = self.replaced()
        if not rows:
            return None
        parts = [
            f"{k} {_short(r['value'])} (protocol: {' / '.join(_short(v) for v in r['protocol'])})"
            for k, r in rows.items()
        ]
        return (
            f"your flags replace protocol {self.protocol}'s values: {', '.join(parts)}; "
            f"these trials are not {self.protocol}'s record"
        )

    def grid(self) -> tuple[list[str], list[str], list[int]]:
        """(tasks, encoders, seeds) with suite names expanded and comma lists split, validated."""

        from ..tasks import get_task, list_suites, list_tasks

        def split(values: tuple[str, ...]) -> list[str]:
            return [v.strip() for item in values for v in str(item).split(",") if v.strip()]

        protocol = get_protocol(self.protocol)
        for flag, given in (("tasks", self.tasks), ("seeds", self.seeds), ("encoders", self.encoders)):
            if given and not split(given):  # `--tasks ""` once ran the defaults silently
                raise ConfigError(f"sweep --{flag} {' '.join(map(repr, given))} names none: give at least one (e.g. "
                                  f"{EXAMPLES[flag]}), or leave --{flag} out for the protocol's")  # fmt: skip
        default = TrainConfig()
        moved = [k for k in GRID_KEYS if getattr(self.train, k) != getattr(default, k)]
        moved += [k for k in GRID_KEYS if k in explicit_fields(self.train, self.overrides) and k not in moved]
        if moved:
            raise ConfigError(f"a sweep sets {moved} itself: use --tasks, --encoders, --seeds and --protocol instead")
        tasks: list[str] = []
        for t in split(self.tasks) or list(protocol.tasks) or ["door"]:
            tasks += list_tasks(t) if t in list_suites() else [get_task(t).name]
        try:
            seeds = [int(s) for s in split(self.seeds)] or list(protocol.seeds) or [0]
        except ValueError:
            raise ConfigError(f"seeds={self.seeds}: give integers, e.g. --seeds 0,1,2") from None
        encoders = self.columns(split(self.encoders))
        if not (tasks and seeds and encoders):
            raise ConfigError("a sweep needs at least one task, encoder and seed")
        if self.parallel < 1:
            raise ConfigError(f"parallel={self.parallel}: must be >= 1")
        if self.backend == "local":  # a Ray trial's device is its worker's: checked where it starts
            check_device(self.train.execution.device)
        if self.eval_backgrounds < 0:
            raise ConfigError(f"eval_backgrounds={self.eval_backgrounds}: must be >= 0")
        return list(dict.fromkeys(tasks)), list(dict.fromkeys(encoders)), list(dict.fromkeys(seeds))

    def columns(self, specs: list[str]) -> list[str]:
        """The encoder columns ``specs`` (``columns.parse_column``: ``vc1``, ``vc1+adapter:FILE``)
        validated, with the sweep-wide ``--adapter`` put on every encoder column that names none (a
        column is named by its adapter wherever it came from); refused (``ConfigError``, one line): an
        unknown encoder, an adapter that cannot be read, an adapter given both ways, two columns that
        would share a folder name."""
        out: list[str] = []
        for spec in specs:
            col = parse_column(spec)
            check_encoder_name(col.encoder)
            every = self.train.encoder.adapter
            if every is not None and col.encoder != "state":
                if col.adapter is not None:
                    raise ConfigError(f"encoder column {spec!r} names its adapter and --adapter {every} "
                                      "puts one on every encoder: give the adapters in --encoders only")  # fmt: skip
                col = parse_column(f"{col.encoder}{ADAPTER_MARK}{every}")
            check_column(col)
            out.append(col.text)
        named: dict[str, str] = {}
        for spec in dict.fromkeys(out):
            other = named.setdefault(parse_column(spec).slug, spec)
            if other != spec:
                raise ConfigError(f"encoder columns {other!r} and {spec!r} would both be called "
                                  f"{parse_column(spec).slug!r} in trial folders and the report: rename one "
                                  "adapter file (a column is named by its file's stem, or RUN for "
                                  "RUN/adapter.safetensors)")  # fmt: skip
        return out


@dataclass(frozen=True)
class Trial:
    """One (task, encoder, seed) run of a sweep."""

    task: str
    encoder: str
    seed: int
    config: TrainConfig

    @property
    def name(self) -> str:
        return trial_name(self.task, self.encoder, self.seed)


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def _short(v: Any) -> str:
    return ",".join(map(str, v)) if isinstance(v, list | tuple) else str(v)


def trial_config(
    base: TrainConfig,
    task: str,
    encoder: str,
    seed: int,
    weights: str | None = None,
    protocol: str = "dapg",
    overrides: tuple[str, ...] | frozenset[str] | None = None,
) -> TrainConfig:
    """A trial's TrainConfig: the protocol's settings for ``task`` and ``encoder`` (a column:
    ``columns.parse_column``) under the sweep's explicit ones (``overrides``: the fields the user
    gave; ``SweepConfig.overrides``), with the grid's task, observation, adapter and seed."""
    col = parse_column(encoder)
    base = TrainConfig.from_json(base.to_json())  # a plain TrainConfig (not the sweep's CLI view)
    made = get_protocol(protocol).train_config(base, task, col.encoder, overrides=overrides)
    cfg = dataclasses.replace(made, task=task, obs=obs_setting(col.encoder), seed=seed)
    if col.encoder == "state":  # the encoder group's settings do not apply to the state reference row
        cfg = dataclasses.replace(cfg, encoder=EncoderConfig())
    else:
        cfg = cfg.replace(adapter=col.adapter)  # the column's adapter, or none
        if weights is not None:
            cfg = cfg.replace(weights=weights)
    return cfg


NOT_PROTOCOL = frozenset({"seed", "extra", "weights", "adapter", "encoder_backend", "precision", "bf16", "protocol"})
"""Config keys a run may set its own way and still be its protocol's record: the seed, how it is
executed (inference backend and precision, notes, and the ``execution_keys`` of its config:
workers, pipeline, device and drift policy where they do not change its numbers, i.e. not the
worker layout where EMA-BN statistics see the batches) and what is being benchmarked (the
encoder's weights and adapter; random weights are refused by their label instead)."""


def departures(config: dict[str, Any] | TrainConfig, protocol: str) -> dict[str, tuple[Any, Any]]:
    """``{field: (the run's value, the protocol's value)}`` for every setting of a run's config (a
    ``TrainConfig``, or an upgraded ``config.json`` config) that differs from what ``hindex-rl sweep
    --protocol`` runs for its task, observation and seed, both resolved (task defaults filled in);
    ``NOT_PROTOCOL`` and ``execution_keys`` (execution settings, the weights benchmarked) aside.

    The one decider of what departs from a protocol: the sweep's launch line and its record
    (``SweepConfig.replaced``, ``sweep.json``'s ``overrides.replaced``), the report's list of
    changed settings and ``verify``'s record check all read it, so they cannot disagree."""
    cfg = config if isinstance(config, TrainConfig) else TrainConfig.from_json(config)
    ran = cfg.resolved().to_json()
    encoder = obs_encoder(cfg.obs) or "state"
    want = trial_config(TrainConfig(), cfg.task, encoder, int(cfg.seed), protocol=protocol)
    want_d = want.resolved().to_json()
    exempt = NOT_PROTOCOL | execution_keys(ran)
    return {k: (v, want_d[k]) for k, v in ran.items() if k not in exempt and want_d.get(k) != v}


def enumerate_trials(cfg: SweepConfig, weights: dict[str, str] | None = None) -> list[Trial]:
    """Every trial of the grid, task-major (so a task's demo features are cached before its seeds).

    ``weights`` (encoder -> weights to use) keeps only the encoders it names; None keeps all.
    """
    tasks, encoders, seeds = cfg.grid()
    kept = encoders if weights is None else [e for e in encoders if e in weights]
    return [
        Trial(t, e, s, trial_config(cfg.train, t, e, s, (weights or {}).get(e), cfg.protocol, cfg.overrides))
        for t in tasks
        for e in kept
        for s in seeds
    ]


@dataclass
class WeightsPlan:
    """Which weights each encoder of a sweep runs with, and the encoders that cannot run."""

    weights: dict[str, str]
    """encoder -> the ``weights`` setting its trials use (``random`` for a random-weight run)."""
    skipped: dict[str, str]
    """encoder -> why it is skipped (official weights missing, no --allow-random-weights)."""
    broken: dict[str, str]
    """encoder -> why it cannot be built (its trials fail)."""
    random: list[str]
    """Encoders that run with RANDOM WEIGHTS."""
    missing: dict[str, str] = field(default_factory=dict)
    """encoder -> why its official weights are unavailable (random-weight runs)."""

    def lines(self) -> list[str]:
        """One line per encoder that does not run with the weights asked for."""
        out = [f"{e} cannot be built: {why} (its trials fail; the others run)" for e, why in self.broken.items()]
        out += [f"{e}: official weights unavailable ({why}); running with RANDOM WEIGHTS" for e, why in
                self.missing.items()]  # fmt: skip
        return out + [f"skipping {e}: {why}" for e, why in self.skipped.items()]


def plan_weights(cfg: SweepConfig, tasks: list[str], encoders: list[str]) -> WeightsPlan:
    """Check each encoder's weights (``check_encoder``) and decide what its trials run with."""
    plan = WeightsPlan({"state": "official"}, {}, {}, [])
    for enc in encoders:
        col = parse_column(enc)
        if col.encoder == "state":
            continue
        why = check_encoder(enc, cfg.train, tasks)
        if why is None:
            plan.weights[enc] = cfg.train.encoder.weights
        elif why[0] == "broken":
            plan.weights[enc] = cfg.train.encoder.weights
            plan.broken[enc] = why[1]
        elif cfg.allow_random_weights:
            plan.weights[enc] = "random"
            plan.random.append(enc)
            plan.missing[enc] = why[1]
        else:
            plan.skipped[enc] = why[1]
        if col.adapter is not None and enc in plan.missing:  # the adapter must fit the weights that will run
            check_adapter_fits(col, None)
    if cfg.train.encoder.weights == "random":
        plan.random = [e for e in encoders if e != "state" and e not in plan.broken]
    return plan


def adapter_records(encoders: list[str]) -> dict[str, dict[str, Any]]:
    """``{column: {"encoder", "adapter", "name", "sha256"}}`` for the grid's columns with an adapter:
    what ``sweep.json`` records of them (each trial's ``config.json`` records the digest of the file
    its encoder loaded, ``adapter_sha256``)."""
    from hindex_repr.io import file_digest

    out: dict[str, dict[str, Any]] = {}
    for spec in encoders:
        col = parse_column(spec)
        if col.adapter is None:
            continue
        path = Path(col.adapter).expanduser()
        path = path / ADAPTER_FILE if path.is_dir() else path
        out[spec] = {"encoder": col.encoder, "adapter": col.adapter, "name": col.name,
                     "sha256": file_digest(path) if path.is_file() else None}  # fmt: skip
    return out


def check_adapter_fits(col: Column, weights: str | None) -> None:
    """Build ``col``'s encoder with ``weights`` (None: random) and its adapter; raise ``ConfigError``
    (the sweep is refused before launch) when the adapter was made for another base encoder, other
    base weights or another architecture (``AdapterMismatchError``)."""
    try:
        load_encoder(col.encoder, weights=weights, adapter=col.adapter)
    except AdapterMismatchError as exc:
        raise ConfigError(adapter_refusal(col, exc)) from None


def adapter_refusal(col: Column, exc: Exception) -> str:
    """The one line that refuses a sweep whose column ``col`` has an adapter that does not fit."""
    return (f"encoder column {col.text!r}: {one_line(exc).rstrip('.')}; give an adapter made on this encoder's "
            "weights (hindex-repr stage2 --encoder ENCODER ...), nothing ran")  # fmt: skip


def check_encoder_name(name: str) -> None:
    """Raise ``ConfigError`` unless ``name`` is 'state' or a known encoder name
    (``hindex_repr.load.check_encoder_name``: a zoo name, a timm model, or a factory)."""

    if name == "state":
        return
    try:
        check(name)
    except UnknownEncoderError as exc:
        raise ConfigError(one_line(exc).rstrip(".") + "; or state, the privileged-state reference") from None


def check_encoder(name: str, base: TrainConfig, tasks: list[str]) -> tuple[str, str] | None:
    """Whether column ``name``'s weights (as ``base`` asks for them) can be had here: None if so, else
    ``("missing", why)`` (official weights absent: skipped, or random with --allow-random-weights)
    or ``("broken", why)`` (a user factory that cannot be imported or raises: its trials fail). An
    adapter that does not fit the weights it would run on refuses the sweep (``ConfigError``)."""

    col = parse_column(name)
    name, adapter = col.encoder, col.adapter
    if base.encoder.weights == "random" and not is_external(name):
        if adapter is not None:
            check_adapter_fits(col, None)
        return None
    weights = None if base.encoder.weights == "random" else base.encoder.weights
    try:
        per_task = weights == "official" and adapter is None and has_task_weights(name)
        for t in tasks if per_task else [None]:  # an encoder with per-task weights: each task's
            load_encoder(name, weights=weights, adapter=adapter, task=t)
    except AdapterMismatchError as exc:  # the weights loaded and the adapter does not fit them: refused
        raise ConfigError(adapter_refusal(col, exc)) from None
    except UnknownEncoderError as exc:
        return ("broken", one_line(exc))
    except HindexError as exc:
        return ("broken" if is_factory(name) else "missing", one_line(exc))
    except Exception as exc:  # a user's factory raised: its trials fail, the others run
        if not is_factory(name):
            raise
        return ("broken", f"factory {name} raised {type(exc).__name__}: {one_line(exc)}")
    return None


def is_factory(name: str) -> bool:
    """``package.module:factory`` (a user's own encoder, in a column or not), not a zoo or timm name."""

    return parse_encoder_name(parse_column(name).encoder).kind == "factory"


def trial_state(out: Path, cfg: TrainConfig) -> tuple[str, list[str]]:
    """What a sweep does with trial folder ``out`` for ``cfg``: ``("new" | "skip" | "resume" |
    "overwrite" | "conflict", differences)``. A folder holding a run made with other settings is a
    conflict (never skipped, never counted as this sweep's trial)."""

    if not (out / CONFIG).is_file():
        return ("overwrite" if out.exists() else "new"), []
    try:
        stored = read_json(out / CONFIG, what="run config").get("config", {})
        done = read_json(out / DONE, what="DONE file") if (out / DONE).is_file() else {}
        stored = TrainConfig.upgrade_json(stored, bc_only=done.get("bc_only"))
    except (HindexError, OSError, ValueError, TypeError) as exc:  # unreadable or foreign: not this sweep's
        return "conflict", [f"{CONFIG} unreadable ({exc})"]
    new = cfg.resolved().to_json()
    same = SAME_TRIAL_KEYS | (execution_keys(stored) & execution_keys(new))
    changes = [c for c in config_changes(stored, new) if c.split(":")[0] not in same]
    if (stored.get("iterations") or 0) > (new.get("iterations") or 0) and (out / DONE).is_file():
        changes.append(f"iterations: {stored.get('iterations')} -> {new.get('iterations')}")
    if changes:
        return "conflict", changes
    if (out / DONE).is_file() and stored.get("iterations") == new.get("iterations"):
        return "skip", []
    return ("resume" if (out / CHECKPOINT).is_file() else "overwrite"), []


def run_trial(trial: dict[str, Any]) -> dict[str, Any]:
    """Run one trial (a plain dict, so it travels to pool workers and Ray); never raises for a
    bad trial: the outcome says done, failed (a HindexError: the reason) or crashed (a bug)."""

    from ..trainer import train

    out = Path(trial["out"])
    t0 = time.perf_counter()
    if trial.get("error"):
        return {"name": trial["name"], "status": "failed", "error": trial["error"], "wall_s": 0.0}
    cfg = TrainConfig.from_json(trial["config"])
    try:
        mode, changes = trial_state(out, cfg)
        if mode == "conflict":
            if not trial.get("overwrite"):
                return {
                    "name": trial["name"],
                    "status": "failed",
                    "error": f"{out} holds a run with other settings ({'; '.join(changes[:4])})",
                    "wall_s": 0.0,
                }
            mode = "overwrite"
        skipped = mode == "skip"
        if not skipped:
            from ..progress import PhaseLog
            from .estimate import PeakMemory

            # a line per phase, never silent for more than 20 s; the trial's own peak memory measured
            with PhaseLog(trial["name"]) as phases, PeakMemory() as memory:
                train(cfg, out, mode=mode, progress=phases)  # type: ignore[arg-type]
            peak = {"peak_mem_mb": round(memory.peak_mb, 1)}
        if trial.get("eval_backgrounds") and read_eval(out, BACKGROUNDS) is None:
            from ..evaluate import load_run

            run = load_run(out)
            scenes = run.evaluate_backgrounds(trial["eval_backgrounds"])
            write_eval(out, BACKGROUNDS, {"iteration": run.iteration, "scenes": scenes})
    except HindexError as exc:
        return {"name": trial["name"], "status": "failed", "error": one_line(exc), "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # a bug: keep the traceback beside the trial, go on with the sweep
        (out.parent / f"{trial['name']}.error.txt").write_text(traceback.format_exc())
        return {"name": trial["name"], "status": "crashed", "error": repr(exc), "wall_s": time.perf_counter() - t0}
    result = {"name": trial["name"], "status": "done", "skipped": skipped, **_final(out)}
    if not skipped:
        result["wall_s"] = time.perf_counter() - t0
        result |= peak
        # where the time went, phase by phase (what the estimate predicted per phase, beside it)
        phases = read_json(out / DONE, what="DONE file").get("phases_s")
        if phases:
            result["phases_s"] = phases
    return result


def check_simulation(trials: list[Trial], *, strict: bool) -> dict[str, dict]:
    """Each distinct simulation of ``trials`` fingerprinted once, before any trial starts: a
    drifted one is logged (or, ``strict``, refuses the sweep) here rather than in every trial."""
    from .. import simcheck

    seen: dict[str, dict] = {}
    for t in trials:
        cfg = t.config.resolved()
        kw = cfg.env_kwargs()
        pixels = cfg.obs != "state"
        key = json.dumps([cfg.task, pixels, {k: v for k, v in kw.items() if k not in ("width", "height")}],
                         sort_keys=True, default=str)  # fmt: skip
        if key in seen:
            continue
        # the fingerprint each trial records (under --sim warp: Warp measured against MuJoCo C), so the
        # verdict logged here is the one every trial of this simulation will report
        fp = seen[key] = simcheck.run_fingerprint(cfg.task, kw, pixels=pixels)
        simcheck.enforce(fp, strict=strict, where=f"{cfg.task} ({'pixels' if pixels else 'state'}): ")
        log.info("%s %s: %s", cfg.task, "pixels" if pixels else "state", simcheck.describe(fp))
    return seen


FORCE_HINT = "pass --force to start it anyway"


def budget_refusals(estimates: dict, out: Path, parallel: int, force: bool = False) -> tuple[list[str], list[str]]:
    """(refusals, warnings) before launch: what cannot fit this machine (disk, memory) is refused;
    a sweep predicted to run beyond ``LONG_WALL_S`` is refused too unless ``force`` (then warned)."""
    from .estimate import check_budget

    refuse, warn = check_budget(estimates, out, parallel)
    if not force:
        refuse, warn = refuse + [f"{w}; {FORCE_HINT}" for w in warn], []
    return refuse, warn


def enforce_budget(estimates: dict, out: Path, parallel: int, force: bool = False) -> None:
    """Refuse (``ConfigError``) a sweep whose predicted disk or memory cannot fit this machine, or
    that is predicted to run for more than a week and is not forced; a forced one is warned about."""
    refuse, warn = budget_refusals(estimates, out, parallel, force)
    for line in warn:
        log.warning("%s", line)
    if refuse:
        raise ConfigError("; ".join(refuse) + " (predicted before launch; nothing ran)")


def _log_probe(trial: Trial, probe) -> None:
    log.info("probed %s's layout in %.1f s: %.1f ms per env step, %.1f ms per demo frame",
             trial.name, probe.probe_s, 1e3 * probe.step_s, 1e3 * probe.demo_frame_s)  # fmt: skip


def _eta(trials: dict, estimates: dict, spent: float, worked: int, left: int, parallel: int,
         layouts: dict | None = None) -> str:
    """The sweep's one ETA: each unfinished trial's prediction, scaled by how the finished trials
    of its layout (``layouts``: name -> ``estimate.layout_key``) compared with theirs (a state
    trial's pace says nothing about a pixel trial's); without predictions, the mean of finished
    trials."""
    from .estimate import _dur

    layouts = layouts or {}
    pending = [n for n, t in trials.items() if t.get("status") == "pending"]
    if estimates and all(n in estimates for n in pending):
        done = [n for n, t in trials.items() if t.get("status") == "done" and t.get("wall_s") and not t.get("skipped")]
        pairs: dict[Any, list[tuple[float, float]]] = {}
        for n in done:
            if n in estimates:
                pairs.setdefault(layouts.get(n), []).append((trials[n]["wall_s"], estimates[n].wall_s))

        def scale(name: str) -> float:
            got = pairs.get(layouts.get(name))
            return sum(a for a, _ in got) / sum(p for _, p in got) if got and sum(p for _, p in got) > 0 else 1.0

        return _dur(sum(scale(n) * estimates[n].wall_s for n in pending) / max(parallel, 1))
    return _dur(spent / max(worked, 1) * left)


KEPT_ON_RESTART = ("wall_s", "estimate", "peak_mem_mb", "phases_s")
"""What a restarted sweep keeps of a trial's earlier record (what it cost, and its prediction)."""


def _final(out: Path, row: dict | None = None) -> dict[str, Any]:

    row = row or read_metrics(out / "metrics.csv")[-1]
    return {"eval_success": row.get("eval_success"), "eval_return": row.get("eval_return")}


def run_sweep(cfg: SweepConfig, out: str | Path, *, progress: bool = True) -> Path:
    """Run (or continue) a sweep into ``out``; returns the path of ``sweep.json``.

    Refused before any work (``ConfigError``): an unknown encoder, and trial folders holding runs
    made with other settings (unless ``cfg.overwrite``). SIGTERM ends the sweep like Ctrl-C: its
    trial processes are stopped and every trial stays resumable."""
    from tqdm.auto import tqdm

    from .executors import run_local, run_ray, sigterm_as_interrupt

    tasks, encoders, seeds = cfg.grid()
    protocol = get_protocol(cfg.protocol)
    out = Path(out)
    if (out / CONFIG).is_file():
        raise RunDirError(f"{out} is a run folder (it holds {CONFIG}), not a sweep folder; choose another --out")
    check_writable(out)
    # weights, generated demos and the demo-feature cache are written there: one line now, not a
    # crash per trial
    check_writable(hindex_home(), flag="$HINDEX_HOME")
    out.mkdir(parents=True, exist_ok=True)
    lock = folder_lock(out / ".sweep.lock", f"sweep folder {out}", "choose another --out")
    try:
        plan = plan_weights(cfg, tasks, encoders)
        weights, skipped, broken, random_weights = plan.weights, plan.skipped, plan.broken, plan.random
        for line in plan.lines():
            log.warning("%s", line)
        replaced = cfg.replaced()
        if replaced:
            log.warning("%s", cfg.replaced_line())
        trials = enumerate_trials(cfg, weights)
        states = {
            t.name: ("failed", []) if t.encoder in broken else trial_state(out / t.name, t.config) for t in trials
        }
        if not cfg.overwrite:
            conflicts = [f"{n}: {'; '.join(ch[:3])}" for n, (state, ch) in states.items() if state == "conflict"]
            if conflicts:
                more = f" (and {len(conflicts) - 2} more trials)" if len(conflicts) > 2 else ""
                raise ConfigError(
                    f"{out} holds trials run with other settings: {' | '.join(conflicts[:2])}{more}; pass "
                    "--overwrite to re-run them, or choose a new --out"
                )
        to_run = [t for t in trials if states[t.name][0] not in ("skip", "failed")]
        check_simulation(to_run, strict=cfg.train.execution.strict_sim)
        estimates = {}
        if cfg.estimate and to_run:
            from .estimate import estimate_trials, format_table

            estimates = estimate_trials(to_run, on_probe=_log_probe, out=out, parallel=cfg.parallel,
                                        in_process=cfg.backend == "local" and cfg.parallel == 1)  # fmt: skip
            for line in format_table(to_run, estimates, cfg.parallel):
                log.info("%s", line)
            enforce_budget(estimates, out, cfg.parallel, cfg.force)
        previous = {}
        if (out / SWEEP_FILE).is_file():  # its trials' wall times and estimates carry over: never dropped silently
            try:
                previous = read_json(out / SWEEP_FILE, what="sweep file").get("trials", {})
                if not isinstance(previous, dict):
                    raise DataError(f"its 'trials' is a {type(previous).__name__}, not an object")
            except (DataError, AttributeError) as exc:
                raise DataError(
                    f"{out / SWEEP_FILE} cannot be read ({one_line(exc)}): it holds the finished trials' wall "
                    "times; restore it, or move it aside to start the record afresh (the run folders are kept)"
                ) from None
        doc: dict[str, Any] = {
            "format": SWEEP_FORMAT,
            "grid": {"tasks": tasks, "encoders": encoders, "seeds": seeds},
            "protocol": cfg.protocol,
            "protocol_record": protocol.to_json(),
            "statistic": protocol.statistic,
            "backend": cfg.backend,
            "train": cfg.train.to_json(),
            "overrides": {
                "fields": {k: _jsonable(v) for k, v in cfg.train.to_json().items() if k in cfg.explicit()},
                "replaced": replaced,
            },
            "library": library_info(),
            "skipped_encoders": skipped,
            "failed_encoders": broken,
            "random_weight_encoders": random_weights,
            "adapters": adapter_records(encoders),
            "trials": {
                t.name: {
                    "task": t.task,
                    "encoder": t.encoder,
                    "seed": t.seed,
                    "status": "pending",
                    **{k: v for k, v in previous.get(t.name, {}).items() if k in KEPT_ON_RESTART},
                    **({"estimate": estimates[t.name].to_json()} if t.name in estimates else {}),
                }
                for t in trials
            },
        }
        atomic_write_json(out / SWEEP_FILE, doc)
        jobs = [
            {
                "name": t.name,
                "out": str(out / t.name),
                "config": t.config.to_json(),
                "protocol": cfg.protocol,
                "eval_backgrounds": cfg.eval_backgrounds,
                "overwrite": cfg.overwrite,
                "error": broken.get(t.encoder),
                "state": states[t.name][0],
            }
            for t in trials
        ]
        # the bar shows no ETA of its own: the sweep's one ETA (per-layout predictions) is its postfix
        bar = tqdm(total=len(jobs), desc="sweep", unit="trial", disable=not progress,
                   bar_format="{desc}: {n_fmt}/{total_fmt} trials |{bar}| {elapsed} elapsed{postfix}")  # fmt: skip
        from .estimate import layout_key

        layouts = {t.name: layout_key(t.config.resolved()) for t in to_run}
        started = time.perf_counter()
        finished = 0
        worked = 0

        def on_done(result: dict[str, Any]) -> None:
            nonlocal finished, worked
            finished += 1
            worked += not result.get("skipped")
            doc["trials"][result["name"]].update({k: v for k, v in result.items() if k != "name"})
            atomic_write_json(out / SWEEP_FILE, doc)
            bar.update(1)
            extra = (
                f"success {result['eval_success']:.2f}"
                if result.get("eval_success") is not None
                else result.get("error", "")
            )
            if result.get("skipped"):
                log.info("[%d/%d] %s already done (%s)", finished, len(jobs), result["name"], extra)
                return
            spent = time.perf_counter() - started
            eta = _eta(doc["trials"], estimates, spent, worked, len(jobs) - finished, cfg.parallel, layouts)
            bar.set_postfix_str(f"ETA {eta}", refresh=True)
            log.info("[%d/%d] %s %s %s (ETA %s)", finished, len(jobs), result["status"], result["name"], extra, eta)

        def on_start(job: dict[str, Any]) -> None:
            if job["state"] not in ("failed", "skip"):
                log.info("%s %s", "resume" if job["state"] == "resume" else "start", job["name"])

        try:
            with sigterm_as_interrupt():
                if cfg.backend == "ray":
                    run_ray(jobs, run_trial, on_done, address=cfg.ray_address, cpus=cfg.trial_cpus, gpus=cfg.trial_gpus)
                else:
                    run_local(jobs, run_trial, on_done, parallel=cfg.parallel, on_start=on_start)
        finally:
            bar.close()
        return out / SWEEP_FILE
    finally:
        lock.release()
