"""What a DAPG run logs: the ``metrics.csv`` columns, TensorBoard scalars, the learning curve."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hindex_repr.figures import atomic_savefig, new_figure
from hindex_repr.rundir import read_metrics

COLUMNS = (
    "iteration",
    "env_steps",
    "eval_return",
    "eval_success",
    "wall_s",
    "train_return",
    "train_success",
    "kl",
    "alpha",
    "demo_weight",
    "vf_loss",
    "bc_loss",
    "t_env",
    "t_features",
    "t_policy",
    "t_update",
    "t_eval",
    "env_steps_per_s",
)
"""``metrics.csv`` of an RL run; iteration 0 is the row right after behaviour cloning."""


class TensorBoardLog:
    """The same rows as TensorBoard scalars against env steps, when tensorboard is installed."""

    def __init__(self, folder: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except Exception:  # tensorboard not installed: CSV only
            self.writer = None
        else:
            self.writer = SummaryWriter(str(folder))

    def log(self, row: dict[str, Any]) -> None:
        if self.writer is None:
            return
        for k, v in row.items():
            if k not in ("iteration", "env_steps") and isinstance(v, int | float):
                self.writer.add_scalar(k, v, global_step=int(row["env_steps"]))
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class RowLog:
    """One writer per metrics row, fanning out to the run's ``metrics.csv`` (the contract's) and
    TensorBoard: the trainer logs each row once."""

    def __init__(self, csv_log: Any, tensorboard: TensorBoardLog) -> None:
        self.csv, self.tensorboard = csv_log, tensorboard

    def log(self, row: dict[str, Any]) -> None:
        self.csv.log(row)
        self.tensorboard.log(row)

    def close(self) -> None:
        self.tensorboard.close()


def plot_learning_curve(metrics_csv: Path, out_png: Path, title: str) -> Path:
    """Eval success (and any ``eval_success_<rule>`` the task also reports) and return
    against environment steps."""

    rows = read_metrics(metrics_csv)
    steps = [r["env_steps"] / 1e3 for r in rows]
    fig, ax = new_figure(1, 2, figsize=(10, 3.5))
    alt = sorted({k for r in rows for k in r if k.startswith("eval_success_")})
    ax[0].plot(steps, [100 * r.get("eval_success", float("nan")) for r in rows], marker=".", label="paper rule")
    for k in alt:
        rule = k.removeprefix("eval_success_")
        ax[0].plot(steps, [100 * r.get(k, float("nan")) for r in rows], marker=".", ls="--", label=f"{rule} rule")
    if alt:
        ax[0].legend(loc="upper left", fontsize=8)
    ax[0].set(xlabel="env steps (k)", ylabel="eval success (%)", ylim=(-2, 102), title=title)
    ax[1].plot(steps, [r.get("eval_return", float("nan")) for r in rows], marker=".", color="tab:orange")
    ax[1].set(xlabel="env steps (k)", ylabel="eval return")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    atomic_savefig(fig, out_png, dpi=110)
    return out_png
