"""The run-folder contract: what every hindex run (RL, stage 2, a sweep trial) leaves on disk.

A run folder holds, and a later report needs nothing else:

- ``config.json``: ``{"format", "kind", "config", "library", ...}``: the resolved config, the
  library version, the git commit when the library runs from a checkout, and whatever the run
  adds (encoder identity, env config).
- ``metrics.csv``: one row per logged step, ``iteration`` first; append-only, flushed every row,
  trimmed back to the checkpoint when a run resumes.
- ``checkpoint.safetensors`` (+ ``checkpoint.json``, a readable copy of its state): tensors and
  JSON state, written atomically, so a run continues exactly where it stopped.
- ``DONE.json``: written last, with the final metrics; its presence means the run finished.
- plots (``*.png``) and anything else the run kind adds.

A folder defends itself: it is locked while a run writes into it, a folder that already
holds a run is refused unless the caller resumes or overwrites it, a resume must ask for the
same config (except the keys the run kind declares safe to change), leftovers of killed
atomic writes are removed, and a stale ``DONE.json`` goes as soon as a run continues.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import platform
import shutil
import subprocess
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from .errors import DataError, RunDirError
from .io import FORMAT_KEY, atomic_write_bytes, atomic_write_json, read_json
from .version import __version__

if TYPE_CHECKING:
    import torch

RUN_FORMAT = "hindex.run/1"
"""``config.json``'s ``format`` value: the version of this contract."""
CONFIG = "config.json"
METRICS = "metrics.csv"
CHECKPOINT = "checkpoint.safetensors"
CHECKPOINT_STATE = "checkpoint.json"
DONE = "DONE.json"
LOCK = ".lock"
EVAL_DIR = "eval"
"""Evaluations made after training (``hindex-rl eval``, a sweep's unseen scenes): ``RUN/eval/``."""
BACKGROUNDS = "backgrounds.json"
"""The unseen-scene evaluation inside ``EVAL_DIR``: ``{"iteration", "scenes": [...]}``."""

StartMode = Literal["new", "resume", "overwrite"]


def checkpoint_format(kind: str) -> str:
    """The ``hindex.format`` value of a ``kind`` run's checkpoint (``rl-checkpoint``...)."""
    return f"{kind}-checkpoint"


def library_info() -> dict[str, Any]:
    """Versions and, when the library runs from a git checkout, its commit (None otherwise)."""
    from .hardware import machine_line

    return {
        "hindex_version": __version__,
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "torch": _versions(("torch",))["torch"],
        "platform": platform.platform(),
        "machine": machine_line(),
        "packages": _versions(("mujoco", "gymnasium", "gymnasium-robotics", "openvino", "timm", "numpy")),
    }


def _versions(names: Iterable[str]) -> dict[str, str | None]:
    """Installed versions (from package metadata; nothing is imported), None where absent."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = None
    return out


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and len(commit) == 40 else None


def config_changes(old: Mapping[str, Any], new: Mapping[str, Any], prefix: str = "") -> list[str]:
    """``key: old -> new`` for every leaf that differs between two JSON configs."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, "<absent>"), new.get(k, "<absent>")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += config_changes(a, b, f"{prefix}{k}.")
        elif _jsonable(a) != _jsonable(b):
            out.append(f"{prefix}{k}: {a!r} -> {b!r}")
    return out


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=str))


class MetricsLog:
    """``metrics.csv``: rows appended and flushed one by one under a fixed header.

    ``resume_iteration`` keeps only the rows up to a checkpoint's iteration (the rest were
    logged after it and will be logged again); ``None`` starts an empty file.
    """

    def __init__(self, path: Path, columns: Sequence[str], *, resume_iteration: int | None = None) -> None:
        if not columns or columns[0] != "iteration":
            raise ValueError(f"metrics columns must start with 'iteration', got {list(columns)[:3]}")
        self.path, self.columns = path, list(columns)
        rows: list[dict[str, str]] = []
        if resume_iteration is not None and path.is_file():
            rows = [r for r in read_metrics_rows(path) if int(float(r["iteration"])) <= resume_iteration]
        lines = [self.columns] + [[r.get(c, "") for c in self.columns] for r in rows]
        atomic_write_bytes(path, _csv_bytes(lines))

    def log(self, row: Mapping[str, Any]) -> None:
        """Append one row (keys outside the header are ignored, missing ones left empty)."""
        unknown = set(row) - set(self.columns)
        if "iteration" not in row:
            raise ValueError(f"a metrics row needs 'iteration' (got {sorted(row)[:5]}; unknown {sorted(unknown)})")
        with open(self.path, "a", newline="") as f:
            csv.writer(f).writerow([_cell(row.get(c)) for c in self.columns])
            f.flush()
            os.fsync(f.fileno())


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _csv_bytes(lines: Iterable[Sequence[str]]) -> bytes:
    import io

    buf = io.StringIO()
    csv.writer(buf).writerows(lines)
    return buf.getvalue().encode()


def read_metrics_rows(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of a ``metrics.csv`` as strings (empty cells kept as '')."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def read_metrics(path: str | os.PathLike[str]) -> list[dict[str, float]]:
    """The rows of a ``metrics.csv`` as floats (empty cells dropped)."""
    return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in read_metrics_rows(path)]


@dataclass
class RunDir:
    """One run folder, opened for writing by one process (see the module docstring).

    Use ``RunDir.start(path, kind, config, mode=...)``; ``close()`` (or the context manager)
    releases the lock.
    """

    path: Path
    kind: str
    resumed: bool = False
    created: bool = False
    """Whether ``start`` made the folder (then a run that fails before its first checkpoint
    removes it again, leaving no empty run folder behind)."""
    _lock: Any = field(default=None, repr=False)

    # --- opening ------------------------------------------------------------------------------

    @classmethod
    def start(
        cls,
        path: str | os.PathLike[str],
        kind: str,
        config: Mapping[str, Any],
        *,
        mode: StartMode = "new",
        resumable: Iterable[str] = (),
        hint: str = "",
        upgrade: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
    ) -> RunDir:
        """Open ``path`` for a ``kind`` run with ``config`` (the resolved, JSON-able config).

        ``mode="new"`` refuses a folder that already holds a run; ``"resume"`` continues one
        (its stored config must equal ``config`` except for the ``resumable`` keys) or starts
        one in an empty folder; ``"overwrite"`` deletes a previous run of this library first.
        Nothing in the folder changes when the call is refused. ``hint`` is appended to the
        refusals (e.g. the CLI flag to use). ``upgrade`` maps a stored config written by an earlier
        version to today's fields before the comparison.
        """
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise RunDirError(f"run folder {path} is a file; give a folder path")
        check_writable(path)
        created = not path.exists()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunDirError(f"cannot create the run folder {path} ({exc.strerror}); choose another --out") from None
        run = cls(path, kind, created=created)
        run._acquire()
        try:
            run._prepare(config, mode, set(resumable), hint, upgrade)
        except BaseException:
            run.close(discard=True)
            raise
        return run

    def _acquire(self) -> None:
        self._lock = folder_lock(self.path / LOCK, f"run folder {self.path}", "choose another folder")

    def _prepare(
        self,
        config: Mapping[str, Any],
        mode: StartMode,
        resumable: set[str],
        hint: str,
        upgrade: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
    ) -> None:
        holds_run = any((self.path / f).exists() for f in (CONFIG, METRICS, CHECKPOINT, DONE))
        stored = self._stored_config() if (self.path / CONFIG).is_file() else None
        if stored is not None and stored.get("kind", self.kind) != self.kind:
            raise RunDirError(
                f"{self.path} holds a {stored.get('kind')!r} run, not a {self.kind!r} run; choose another folder"
            )
        if mode == "new" and holds_run:
            state = "a finished" if (self.path / DONE).is_file() else "an unfinished"
            raise RunDirError(
                f"{self.path} already holds {state} run; resume it, overwrite it, or choose another folder"
                + (f" ({hint})" if hint else "")
            )
        if mode == "overwrite" and holds_run:
            if stored is None and any(p.name != LOCK for p in self.path.iterdir()):
                raise RunDirError(f"{self.path} is not a hindex run folder (no {CONFIG}); refusing to delete it")
            for p in self.path.iterdir():
                if p.name == LOCK:
                    continue
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        if mode == "resume" and stored is not None:
            old = stored.get("config", {})
            old = upgrade(old) if upgrade is not None else old
            changes = [c for c in config_changes(old, dict(config)) if c.split(":")[0] not in resumable]
            if changes:
                allowed = ", ".join(sorted(resumable)) or "none"
                raise RunDirError(
                    f"cannot resume {self.path} with a different config: {'; '.join(changes[:6])}. Resume "
                    f"with the stored settings (only {allowed} may change) or start a new folder"
                )
            self.resumed = self.has_checkpoint
        self.remove_stale_temp_files()
        if self.resumed or mode == "resume":
            (self.path / DONE).unlink(missing_ok=True)  # the run continues: it is not done any more

    def _stored_config(self) -> dict[str, Any]:
        doc = read_json(self.path / CONFIG, what="run config")
        fmt = doc.get("format") if isinstance(doc, dict) else None
        if fmt != RUN_FORMAT:
            raise RunDirError(
                f"{self.path / CONFIG} is not a hindex run config (format {fmt!r}, expected {RUN_FORMAT!r}); "
                "choose another folder"
            )
        return doc

    def remove_stale_temp_files(self) -> list[Path]:
        """Delete leftovers of killed atomic writes (``.name.*.tmp`` / ``.part``)."""
        stale = [p for p in self.path.rglob(".*") if p.is_file() and p.suffix in (".tmp", ".part")]
        for p in stale:
            p.unlink(missing_ok=True)
        return stale

    def close(self, *, discard: bool = False) -> None:
        """Release the folder's lock; with ``discard``, also remove a folder this run created
        if it holds no checkpoint yet (a run that failed while setting up)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        if discard and self.created and not self.has_checkpoint and self.path.is_dir():
            shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the files --------------------------------------------------------------------------

    def write_config(self, config: Mapping[str, Any], **extra: Any) -> Path:
        """``config.json``: the resolved config plus library info and ``extra`` sections."""
        doc = {"format": RUN_FORMAT, "kind": self.kind, "config": dict(config), "library": library_info(), **extra}
        return atomic_write_json(self.path / CONFIG, doc)

    def metrics(self, columns: Sequence[str], *, resume_iteration: int | None) -> MetricsLog:
        """The run's ``metrics.csv`` (see ``MetricsLog``)."""
        return MetricsLog(self.path / METRICS, columns, resume_iteration=resume_iteration)

    @property
    def has_checkpoint(self) -> bool:
        return (self.path / CHECKPOINT).is_file()

    def save_checkpoint(self, tensors: Mapping[str, torch.Tensor], state: Mapping[str, Any]) -> Path:
        """Tensors + JSON state in one atomic safetensors file, and a readable JSON copy."""
        path = self.path / CHECKPOINT
        from .tensors import save_safetensors_atomic  # torch: only where a checkpoint is written

        save_safetensors_atomic(path, tensors, {FORMAT_KEY: checkpoint_format(self.kind), "state": json.dumps(state)})
        atomic_write_json(self.path / CHECKPOINT_STATE, dict(state))
        return path

    def load_checkpoint(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """What ``save_checkpoint`` wrote (format checked)."""
        return load_checkpoint(self.path / CHECKPOINT, self.kind)

    def finish(self, final: Mapping[str, Any]) -> Path:
        """``DONE.json`` with the final metrics: written last, it marks the run finished."""
        return atomic_write_json(self.path / DONE, {"kind": self.kind, **dict(final)})


def load_checkpoint(path: str | os.PathLike[str], kind: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """A ``kind`` run's checkpoint file: (tensors, state); any other file raises ``DataError``."""
    from .tensors import read_safetensors  # torch: only where a checkpoint is read

    tensors, meta = read_safetensors(path)
    if meta.get(FORMAT_KEY) != checkpoint_format(kind):
        raise DataError(
            f"{path} is not a hindex {kind} checkpoint (format {meta.get(FORMAT_KEY)!r}, expected "
            f"{checkpoint_format(kind)!r})"
        )
    return tensors, json.loads(meta["state"])


def check_writable(path: str | os.PathLike[str], *, flag: str = "--out") -> None:
    """Raise ``RunDirError`` unless ``path`` (or its nearest existing parent) is a writable folder.

    Commands call it before any expensive work, so an unwritable ``--out`` fails in seconds;
    ``flag`` names the option the path came from in the error.
    """
    import tempfile

    path = Path(path)
    probe = path
    while not probe.exists() and not probe.is_symlink():
        probe = probe.parent
    if not probe.is_dir():
        what = "is a file" if probe == path else f"has a file on its path ({probe})"
        raise RunDirError(f"cannot write {path}: it {what}, where a folder is expected; choose another {flag}")
    try:  # a real write: file modes alone do not tell (root, read-only mounts, /proc)
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        why = exc.strerror
        raise RunDirError(f"cannot write {path}: {probe} is not writable ({why}); choose another {flag}") from None


# --- reading ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSummary:
    """What ``validate_run_dir`` found in a valid run folder."""

    path: Path
    kind: str
    config: dict[str, Any]
    document: dict[str, Any]
    """The whole ``config.json``."""
    rows: int
    last_iteration: int | None
    checkpoint_iteration: int | None
    done: dict[str, Any] | None


def validate_run_dir(path: str | os.PathLike[str], kind: str | None = None) -> RunSummary:
    """Check a run folder against the contract; raise ``RunDirError`` listing every problem.

    config.json: this contract's format, a kind (``kind`` when given), config and library
    sections; metrics.csv: an ``iteration`` column rising strictly; the checkpoint: readable,
    of the run's kind, its JSON copy equal to its state; DONE.json (when present): its
    ``iteration`` equals the last metrics row and the checkpoint's.
    """
    p = Path(path)
    errs: list[str] = []
    doc: dict[str, Any] = {}
    try:
        doc = read_json(p / CONFIG, what="run config")
    except DataError as exc:
        errs.append(str(exc))
    if doc:
        if doc.get("format") != RUN_FORMAT:
            errs.append(f"{CONFIG}: format {doc.get('format')!r}, expected {RUN_FORMAT!r}")
        for key in ("kind", "config", "library"):
            if key not in doc:
                errs.append(f"{CONFIG}: no {key!r} section")
        if kind is not None and doc.get("kind") != kind:
            errs.append(f"{CONFIG}: kind {doc.get('kind')!r}, expected {kind!r}")
    run_kind = doc.get("kind", kind or "?")
    rows: list[dict[str, str]] = []
    if not (p / METRICS).is_file():
        errs.append(f"no {METRICS}")
    else:
        rows = read_metrics_rows(p / METRICS)
        its = [int(float(r["iteration"])) for r in rows if r.get("iteration", "") != ""]
        if len(its) != len(rows):
            errs.append(f"{METRICS}: rows without an iteration")
        if any(b <= a for a, b in itertools.pairwise(its)):
            errs.append(f"{METRICS}: iterations do not rise strictly: {its[:10]}")
    ckpt_it = None
    if (p / CHECKPOINT).is_file():
        try:
            _, state = load_checkpoint(p / CHECKPOINT, run_kind)
            ckpt_it = state.get("iteration")
            copy_path = p / CHECKPOINT_STATE
            copy = read_json(copy_path, what="checkpoint state") if copy_path.is_file() else None
            if copy is not None and _jsonable(copy) != _jsonable(state):
                errs.append(f"{CHECKPOINT_STATE} differs from the state inside {CHECKPOINT}")
        except DataError as exc:
            errs.append(str(exc))
    done = None
    if (p / DONE).is_file():
        try:
            done = read_json(p / DONE, what="DONE file")
        except DataError as exc:
            errs.append(str(exc))
        last = int(float(rows[-1]["iteration"])) if rows else None
        if done is not None and done.get("iteration") not in (last,):
            errs.append(f"{DONE}: iteration {done.get('iteration')} but the last metrics row is {last}")
        if done is not None and ckpt_it is not None and done.get("iteration") != ckpt_it:
            errs.append(f"{DONE}: iteration {done.get('iteration')} but the checkpoint is at {ckpt_it}")
    if errs:
        raise RunDirError(f"{p} is not a valid {kind or ''} run folder: " + "; ".join(errs))
    return RunSummary(
        path=p,
        kind=run_kind,
        config=doc.get("config", {}),
        document=doc,
        rows=len(rows),
        last_iteration=int(float(rows[-1]["iteration"])) if rows else None,
        checkpoint_iteration=ckpt_it,
        done=done,
    )


def eval_file(run: str | os.PathLike[str], name: str, out: str | os.PathLike[str] | None = None) -> Path:
    """Where evaluation ``name`` of run folder ``run`` lives (``RUN/eval/<name>``, or ``out/<name>``)."""
    return Path(out if out is not None else Path(run) / EVAL_DIR) / name


def write_eval(run: str | os.PathLike[str], name: str, doc: Mapping[str, Any],
               out: str | os.PathLike[str] | None = None) -> Path:  # fmt: skip
    """Write an evaluation document (the one writer of ``eval/``: atomic JSON; nothing else of the
    run folder changes, so a finished run stays finished)."""
    return atomic_write_json(eval_file(run, name, out), dict(doc))


def read_eval(run: str | os.PathLike[str], name: str) -> dict[str, Any] | None:
    """An evaluation document of ``run`` (None when it has none)."""
    path = eval_file(run, name)
    return read_json(path, what="evaluation file") if path.is_file() else None


def folder_lock(lock_file: str | os.PathLike[str], what: str, other: str) -> Any:
    """The exclusive lock of a folder (a run's ``.lock``, a sweep's), held at once or refused:
    ``RunDirError`` '<what> is in use by another process ...; wait for it to finish or <other>'.
    The lock goes with the process, so a killed run never leaves its folder locked."""
    from filelock import FileLock, Timeout

    lock = FileLock(str(lock_file), timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise RunDirError(
            f"{what} is in use by another process (its {Path(lock_file).name} is held); wait for it to "
            f"finish or {other}"
        ) from None
    return lock
