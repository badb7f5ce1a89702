"""The runs of a sweep as a report reads them: one ``RunRecord`` per valid run folder, and the rule
that a table cell only averages runs made with the same settings."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hindex_repr.cli_app import one_line
from hindex_repr.errors import ConfigError, RunDirError
from hindex_repr.rundir import CONFIG, METRICS, config_changes, read_metrics, validate_run_dir

from ..config import TrainConfig, obs_encoder
from ..protocols import get_protocol

SWEEP_FILE = "sweep.json"
"""A sweep folder's record of its grid, protocol, estimates and trials (``bench.sweep`` writes it)."""

LAST_K = 3
"""The ``last3`` statistic: the mean eval_success over a run's last this-many logged evaluations."""
CELL_KEYS_IGNORED = frozenset({"seed", "workers", "env_groups", "device", "strict_sim", "extra"})
"""Config keys in which the runs of one table cell may differ."""


@dataclass(frozen=True)
class RunRecord:
    """What a report needs of one run folder."""

    path: Path
    task: str
    encoder: str
    seed: int
    weights: str
    """What the run's encoder weights are: 'pretrained', 'RANDOM WEIGHTS', 'user encoder, pretraining
    not declared', or 'none' (the state reference): ``weights_label`` of its config.json."""
    done: bool
    steps: np.ndarray
    success: np.ndarray
    returns: np.ndarray
    config: dict = field(default_factory=dict)
    train_success: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The learning curve's x: env steps (DAPG) or BC epochs (learner 'bc')."""
    statistic: str = "last3"
    """The statistic of the run's protocol (``score``)."""
    machine: str = "unknown"
    """The CPU (model, ISA, threads) the run recorded in config.json."""
    simulation: dict = field(default_factory=dict)
    """The run's simulation fingerprint (``hindex_rl.simcheck``; empty for runs made before it)."""

    @property
    def random_weights(self) -> bool:
        return self.weights == "RANDOM WEIGHTS"

    def stat(self, name: str) -> float:
        """A seed's score under a named statistic (``hindex_rl.protocols.STATISTICS``)."""
        if name == "final":
            return float(self.success[-1])
        if name == "last3":
            return float(np.mean(self.success[-LAST_K:]))
        if name == "best":
            return float(np.max(self.success))
        if name == "train_rollouts":
            return float(self.train_success[-1]) if len(self.train_success) else float("nan")
        raise ValueError(f"unknown statistic {name!r}")

    @property
    def score(self) -> float:
        """The seed's score under its protocol's statistic."""
        return self.stat(self.statistic)

    @property
    def final_return(self) -> float:
        return float(self.returns[-1])


def success_column(rule: str) -> str:
    """The ``metrics.csv`` column of a run's success rule (``TrainConfig.success_rule``)."""
    return "eval_success" if rule == "paper" else f"eval_success_{rule}"


def collect_runs(root: str | Path, trials: set[str] | None = None) -> tuple[list[RunRecord], list[str]]:
    """Every valid RL run folder below ``root`` (and notes on the folders left out, each with its
    reason). ``trials``: the run folder names that belong (a sweep's grid); others are left out."""

    from ..features import weights_label

    runs, notes = [], []
    for cfg_path in sorted(Path(root).glob(f"*/{CONFIG}")):
        folder = cfg_path.parent
        if trials is not None and folder.name not in trials:
            notes.append(f"left out {folder.name}: not a trial of this sweep's grid (sweep.json)")
            continue
        try:
            summary = validate_run_dir(folder, "rl")
            c0 = summary.config
            column = success_column(c0.get("success_rule", "paper"))
            rows = [r for r in read_metrics(folder / METRICS) if column in r]
        except (RunDirError, ValueError, KeyError) as exc:
            notes.append(f"left out {folder.name}: {one_line(exc)}")
            continue
        if not rows:
            notes.append(f"left out {folder.name}: no evaluations logged yet")
            continue
        c = TrainConfig.upgrade_json(summary.config, bc_only=(summary.done or {}).get("bc_only"))
        bc = c.get("learner") == "bc"
        protocol = c.get("protocol") or ("bc" if bc else "dapg")
        try:
            statistic = get_protocol(protocol).statistic
        except ConfigError:  # a protocol this version does not know: the general learner's statistic
            statistic = "last3"
        runs.append(
            RunRecord(
                path=folder,
                task=c["task"],
                encoder=obs_encoder(c["obs"]) or "state",
                seed=int(c["seed"]),
                weights=weights_label(summary.document.get("features", {})),
                done=summary.done is not None,
                steps=np.array([r["env_steps"] for r in rows]),
                success=np.array([r[column] for r in rows]),
                returns=np.array([r["eval_return"] for r in rows]),
                config=c,
                train_success=np.array([r["train_success"] for r in rows if "train_success" in r]),
                x=np.array([r["iteration"] if bc else r["env_steps"] for r in rows]),
                statistic=statistic,
                machine=str(summary.document.get("library", {}).get("machine", "not recorded")),
                simulation=summary.document.get("simulation") or {},
            )
        )
        if summary.done is None:
            notes.append(f"{folder.name} is unfinished (iteration {summary.last_iteration}); its latest rows are used")
    return runs, notes


def check_cells(runs: list[RunRecord]) -> None:
    """Raise ``ConfigError`` when the runs of one (task, encoder) cell were made with settings that
    differ in anything but the seed (and worker layout): averaging them would mix experiments."""

    first: dict[tuple[str, str], RunRecord] = {}
    for r in runs:
        ref = first.setdefault((r.task, r.encoder), r)
        if ref is r:
            continue
        a = {k: v for k, v in ref.config.items() if k not in CELL_KEYS_IGNORED}
        b = {k: v for k, v in r.config.items() if k not in CELL_KEYS_IGNORED}
        changes = config_changes(a, b)
        if changes:
            raise ConfigError(
                f"runs {ref.path.name} and {r.path.name} of cell ({r.task}, {r.encoder}) were made with other "
                f"settings ({'; '.join(changes[:4])}): their scores cannot be averaged; re-run one with the "
                "other's settings (hindex-rl sweep --overwrite) or report them from separate folders"
            )
