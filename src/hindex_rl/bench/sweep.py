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
import logging
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import tyro

from ..config import TrainConfig

log = logging.getLogger("hindex_rl.sweep")
SWEEP_FORMAT = "hindex.sweep/1"
SWEEP_FILE = "sweep.json"
BACKGROUNDS = Path("eval") / "backgrounds.json"
"""Where a trial's unseen-scene evaluation lands inside its run folder."""


@dataclass
class SweepConfig:
    """Encoders x tasks x seeds, one run folder per trial, on a local process pool or Ray."""

    encoders: tuple[str, ...] = ("state",)
    """Encoders (comma- or space-separated): 'state' (the privileged-state reference), zoo names,
    timm:<model> or package.module:factory."""
    tasks: tuple[str, ...] = ("door",)
    """Tasks or suite names (comma- or space-separated), e.g. door,hammer or adroit."""
    seeds: tuple[str, ...] = ("0",)
    """Seeds (comma- or space-separated integers)."""
    protocol: Literal["dapg", "bc"] = "dapg"
    """'dapg' (the paper's: BC then DAPG) or 'bc' (frozen features + behaviour cloning, then the
    evaluation episodes: the few-shot imitation protocol of VC-1 and R3M)."""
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
    train: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=TrainConfig)
    """Settings of every trial (the same flags as `hindex-rl train`; task, obs and seed come from the grid)."""

    def grid(self) -> tuple[list[str], list[str], list[int]]:
        """(tasks, encoders, seeds) with suite names expanded and comma lists split, validated."""
        from hindex_repr.errors import ConfigError

        from ..tasks import get_task, list_suites, list_tasks

        def split(values: tuple[str, ...]) -> list[str]:
            return [v.strip() for item in values for v in str(item).split(",") if v.strip()]

        default = TrainConfig()
        moved = [k for k in ("task", "obs", "seed") if getattr(self.train, k) != getattr(default, k)]
        if moved:
            raise ConfigError(f"a sweep sets {moved} per trial: use --tasks, --encoders and --seeds instead")
        tasks: list[str] = []
        for t in split(self.tasks):
            tasks += list_tasks(t) if t in list_suites() else [get_task(t).name]
        try:
            seeds = [int(s) for s in split(self.seeds)]
        except ValueError:
            raise ConfigError(f"seeds={self.seeds}: give integers, e.g. --seeds 0,1,2") from None
        encoders = split(self.encoders)
        if not (tasks and seeds and encoders):
            raise ConfigError("a sweep needs at least one task, encoder and seed")
        if self.parallel < 1:
            raise ConfigError(f"parallel={self.parallel}: must be >= 1")
        if self.eval_backgrounds < 0:
            raise ConfigError(f"eval_backgrounds={self.eval_backgrounds}: must be >= 0")
        return list(dict.fromkeys(tasks)), list(dict.fromkeys(encoders)), list(dict.fromkeys(seeds))


@dataclass(frozen=True)
class Trial:
    """One (task, encoder, seed) run of a sweep."""

    task: str
    encoder: str
    seed: int
    config: TrainConfig

    @property
    def name(self) -> str:
        return f"{self.task}__{slug(self.encoder)}__s{self.seed}"


def slug(encoder: str) -> str:
    """An encoder name as a folder-name part (``timm:resnet18`` -> ``timm-resnet18``)."""
    return encoder.replace(":", "-").replace("/", "-")


def trial_config(base: TrainConfig, task: str, encoder: str, seed: int, weights: str | None = None) -> TrainConfig:
    """A trial's TrainConfig: the sweep's settings with the grid's task, observation and seed."""
    obs = "state" if encoder == "state" else f"encoder:{encoder}"
    cfg = dataclasses.replace(base, task=task, obs=obs, seed=seed)
    if encoder == "state":
        cfg = dataclasses.replace(cfg, weights="official", adapter=None, bf16=False)
    elif weights is not None:
        cfg = dataclasses.replace(cfg, weights=weights)
    return cfg


def enumerate_trials(cfg: SweepConfig, weights: dict[str, str] | None = None) -> list[Trial]:
    """Every trial of the grid, task-major (so a task's demo features are cached before its seeds).

    ``weights`` (encoder -> weights to use) keeps only the encoders it names; None keeps all.
    """
    tasks, encoders, seeds = cfg.grid()
    kept = encoders if weights is None else [e for e in encoders if e in weights]
    return [
        Trial(t, e, s, trial_config(cfg.train, t, e, s, (weights or {}).get(e)))
        for t in tasks
        for e in kept
        for s in seeds
    ]


def check_encoder(name: str, base: TrainConfig, tasks: list[str]) -> str | None:
    """Why ``name``'s weights (as ``base`` asks for them) cannot be had here, or None."""
    from hindex_repr import HindexError, load_encoder

    if base.weights == "random":
        return None
    try:
        if name == "hindex" and base.weights == "official" and base.adapter is None:
            for t in tasks:
                load_encoder(name, task=t)
        else:
            load_encoder(name, weights=base.weights, adapter=base.adapter)
    except HindexError as exc:
        from hindex_repr.cli_app import one_line

        return one_line(exc)
    return None


def run_trial(trial: dict[str, Any]) -> dict[str, Any]:
    """Run one trial (a plain dict, so it travels to pool workers and Ray); never raises for a
    bad trial: the outcome says done, failed (a HindexError: the reason) or crashed (a bug)."""
    from hindex_repr.errors import HindexError
    from hindex_repr.rundir import CHECKPOINT, DONE, read_metrics

    from ..trainer import train

    out = Path(trial["out"])
    cfg = TrainConfig.from_json(trial["config"])
    t0 = time.perf_counter()
    skipped = (out / DONE).is_file()
    mode = "resume" if (out / CHECKPOINT).is_file() else "overwrite" if out.exists() else "new"
    try:
        if not skipped:
            train(cfg, out, mode=mode, bc_only=trial["protocol"] == "bc", progress=False)
        if trial.get("eval_backgrounds") and not (out / BACKGROUNDS).is_file():
            from hindex_repr.io import atomic_write_json

            from ..evaluate import load_run

            scenes = load_run(out).evaluate_backgrounds(trial["eval_backgrounds"])
            atomic_write_json(out / BACKGROUNDS, {"scenes": scenes})
    except HindexError as exc:
        from hindex_repr.cli_app import one_line

        return {"name": trial["name"], "status": "failed", "error": one_line(exc), "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # a bug: keep the traceback beside the trial, go on with the sweep
        (out.parent / f"{trial['name']}.error.txt").write_text(traceback.format_exc())
        return {"name": trial["name"], "status": "crashed", "error": repr(exc), "wall_s": time.perf_counter() - t0}
    row = read_metrics(out / "metrics.csv")[-1]
    return {
        "name": trial["name"],
        "status": "done",
        "skipped": skipped,
        "wall_s": time.perf_counter() - t0,
        **_final(out, row),
    }


def _final(out: Path, row: dict | None = None) -> dict[str, Any]:
    from hindex_repr.rundir import read_metrics

    row = row or read_metrics(out / "metrics.csv")[-1]
    return {"eval_success": row.get("eval_success"), "eval_return": row.get("eval_return")}


def run_sweep(cfg: SweepConfig, out: str | Path, *, progress: bool = True) -> Path:
    """Run (or continue) a sweep into ``out``; returns the path of ``sweep.json``."""
    from filelock import FileLock, Timeout
    from tqdm.auto import tqdm

    from hindex_repr.errors import RunDirError
    from hindex_repr.io import atomic_write_json
    from hindex_repr.rundir import check_writable, library_info

    from .executors import run_local, run_ray

    tasks, encoders, seeds = cfg.grid()
    out = Path(out)
    check_writable(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(out / ".sweep.lock"), timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise RunDirError(
            f"sweep folder {out} is in use by another sweep; wait for it or choose another --out"
        ) from None
    try:
        skipped: dict[str, str] = {}
        random_weights: list[str] = []
        weights: dict[str, str] = {"state": "official"}
        for enc in encoders:
            if enc == "state":
                continue
            why = check_encoder(enc, cfg.train, tasks)
            if why is None:
                weights[enc] = cfg.train.weights
            elif cfg.allow_random_weights:
                weights[enc] = "random"
                random_weights.append(enc)
                log.warning("%s: official weights unavailable (%s); running with RANDOM WEIGHTS", enc, why)
            else:
                skipped[enc] = why
                log.warning("skipping %s: %s", enc, why)
        if cfg.train.weights == "random":
            random_weights = [e for e in encoders if e != "state"]
        trials = enumerate_trials(cfg, weights)
        doc: dict[str, Any] = {
            "format": SWEEP_FORMAT,
            "grid": {"tasks": tasks, "encoders": encoders, "seeds": seeds},
            "protocol": cfg.protocol,
            "backend": cfg.backend,
            "train": cfg.train.to_json(),
            "library": library_info(),
            "skipped_encoders": skipped,
            "random_weight_encoders": random_weights,
            "trials": {
                t.name: {"task": t.task, "encoder": t.encoder, "seed": t.seed, "status": "pending"} for t in trials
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
            }
            for t in trials
        ]
        bar = tqdm(total=len(jobs), desc="sweep", unit="trial", disable=not progress)
        started = time.perf_counter()
        finished = 0

        def on_done(result: dict[str, Any]) -> None:
            nonlocal finished
            finished += 1
            doc["trials"][result["name"]].update({k: v for k, v in result.items() if k != "name"})
            atomic_write_json(out / SWEEP_FILE, doc)
            bar.update(1)
            eta = (time.perf_counter() - started) / finished * (len(jobs) - finished)
            extra = (
                f"success {result['eval_success']:.2f}"
                if result.get("eval_success") is not None
                else result.get("error", "")
            )
            log.info("[%d/%d] %s %s %s (ETA %.0f s)", finished, len(jobs), result["status"], result["name"], extra, eta)

        def on_start(job: dict[str, Any]) -> None:
            log.info("start %s", job["name"])

        try:
            if cfg.backend == "ray":
                run_ray(jobs, run_trial, on_done, address=cfg.ray_address, cpus=cfg.trial_cpus, gpus=cfg.trial_gpus)
            else:
                run_local(jobs, run_trial, on_done, parallel=cfg.parallel, on_start=on_start)
        finally:
            bar.close()
        return out / SWEEP_FILE
    finally:
        lock.release()
