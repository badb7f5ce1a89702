"""Run logs: metrics.csv (flushed every row), optional TensorBoard, and a PNG learning curve."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

COLUMNS = [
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
]


class MetricsLog:
    """Appends rows to ``metrics.csv``; on resume, keeps only rows up to the checkpoint."""

    def __init__(self, out: Path, *, resume_iteration: int | None = None) -> None:
        self.path = out / "metrics.csv"
        rows: list[dict[str, str]] = []
        if resume_iteration is not None and self.path.is_file():
            with open(self.path, newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= resume_iteration]
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows(rows)
        self.tb = _tensorboard(out / "tb")

    def log(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore").writerow(row)
            f.flush()
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("iteration", "env_steps") and isinstance(v, int | float):
                    self.tb.add_scalar(k, v, global_step=int(row["env_steps"]))
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def _tensorboard(folder: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # tensorboard not installed: CSV only
        return None
    return SummaryWriter(str(folder))


def read_metrics(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items() if v != ""} for r in csv.DictReader(f)]


def plot_learning_curve(metrics_csv: Path, out_png: Path, title: str) -> Path:
    """Eval success and return against environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(metrics_csv)
    steps = [r["env_steps"] / 1e3 for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(steps, [100 * r["eval_success"] for r in rows], marker=".")
    ax[0].set(xlabel="env steps (k)", ylabel="eval success (%)", ylim=(-2, 102), title=title)
    ax[1].plot(steps, [r["eval_return"] for r in rows], marker=".", color="tab:orange")
    ax[1].set(xlabel="env steps (k)", ylabel="eval return")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
