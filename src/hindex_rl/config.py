"""Run configuration: one dataclass with a docstring per field, and the paper's per-task table.

Per-task values (trajectories per iteration, iterations, EMA-BN momentum) come from the
H-InDex paper / released configs: hammer 100 x 100 (2M steps at horizon 200), door 100 x 200
(4M), pen 200 x 400 (8M at horizon 100), relocate 200 x 300; momentum hammer 0.1, door 0,
pen 0, relocate 0.01. The algorithm constants are the released DAPG settings.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "door": {"trajectories": 100, "iterations": 200, "momentum": 0.0},
    "hammer": {"trajectories": 100, "iterations": 100, "momentum": 0.1},
    "pen": {"trajectories": 200, "iterations": 400, "momentum": 0.0},
    "relocate": {"trajectories": 200, "iterations": 300, "momentum": 0.01},
}


@dataclass
class TrainConfig:
    """Everything that defines a DAPG run; written to ``OUT/config.json``."""

    task: str = "door"
    """Adroit task: door, hammer, pen or relocate."""
    obs: str = "state"
    """Policy input: 'state' or 'encoder:<name>' (features of the camera frame + 24-d proprio)."""
    seed: int = 0
    """Seeds policy init, action noise, minibatch order and environment resets."""
    iterations: int | None = None
    """DAPG iterations after BC (default: the task's paper value)."""
    trajectories: int | None = None
    """Trajectories sampled per iteration (default: the task's paper value)."""
    eval_episodes: int = 25
    """Evaluation episodes after BC and after each iteration (mean action, fixed seeds)."""
    reward: str = "paper"
    """'paper' (H-InDex's rewards), 'v0' (mj_envs v0 dense, the DAPG paper's) or 'dense' (gymnasium-robotics')."""
    demos: str = "human"
    """'human', 'expert' or a demo file path."""
    num_demos: int | None = None
    """Use only the first N demos (default: all, 25 in the paper)."""
    horizon: int | None = None
    """Episode length override (default: the task's paper horizon); for short smoke runs."""
    weights: str = "official"
    """Encoder weights: 'official', 'random' (random init, flagged everywhere) or a file path."""
    adapter: str | None = None
    """BN-affine adapter applied on the encoder (file, folder or hub id)."""
    momentum: float | None = None
    """EMA-BN momentum m (default: the task's paper value; 0 = frozen BatchNorm)."""
    workers: int = 1
    """Parallel environment workers (the encoder stays in the main process)."""
    camera: str | None = None
    """Camera to render (default: the task's paper camera)."""
    size: int = 256
    """Render size; encoders then resize to 256 and centre-crop 224."""
    render_quality: str = "auto"
    """'auto' (fast on software GL, full on GPU), 'fast' or 'full'."""
    device: str | None = None
    """Encoder device (default: cuda if available, else cpu)."""
    bf16: bool = False
    """Cast the encoder to bfloat16 (faster; features drift slightly from fp32)."""
    policy_hidden: tuple[int, ...] = (256, 256)
    """Policy MLP hidden sizes (tanh)."""
    min_log_std: float = -3.0
    """Floor of the policy log-std."""
    bc_epochs: int = 5
    """Behaviour-cloning epochs on the demos before RL."""
    bc_batch_size: int = 32
    bc_lr: float = 1e-3
    vf_hidden: tuple[int, ...] = (128, 128)
    """Value-baseline MLP hidden sizes (ReLU)."""
    vf_lr: float = 1e-3
    vf_weight_decay: float = 1e-3
    vf_batch_size: int = 64
    vf_epochs: int = 2
    gamma: float = 0.995
    """Discount factor."""
    gae_lambda: float = 0.97
    """GAE lambda."""
    step_size: float = 0.05
    """Normalised NPG step delta: alpha = sqrt(delta / g^T F^-1 g)."""
    cg_iters: int = 10
    cg_damping: float = 1e-4
    lam0: float = 0.01
    """DAPG demo weight lambda0."""
    lam1: float = 0.95
    """DAPG demo-weight decay lambda1 (weight lambda0 * lambda1^k at iteration k)."""
    eval_seed: int = 10_000
    """Evaluation episode i resets with seed eval_seed + i, the same every iteration."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes recorded with the run."""

    def resolved(self) -> TrainConfig:
        """A copy with per-task defaults filled in (validated)."""
        from .envs.tasks import get_task

        get_task(self.task)
        d = TASK_DEFAULTS[self.task]
        cfg = dataclasses.replace(
            self,
            iterations=d["iterations"] if self.iterations is None else self.iterations,
            trajectories=d["trajectories"] if self.trajectories is None else self.trajectories,
            momentum=d["momentum"] if self.momentum is None else self.momentum,
        )
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Raise ``ValueError`` naming every bad value and what is accepted."""
        errs = []

        def need(ok: bool, msg: str) -> None:
            if not ok:
                errs.append(msg)

        need(
            self.obs == "state" or self.obs.startswith("encoder:"),
            f"obs={self.obs!r}: use 'state' or 'encoder:<name>'",
        )
        need(self.iterations is None or self.iterations >= 0, f"iterations={self.iterations}: must be >= 0")
        need(
            self.trajectories is None or self.trajectories >= 1,
            f"trajectories={self.trajectories}: must be >= 1",
        )
        need(self.eval_episodes >= 0, f"eval_episodes={self.eval_episodes}: must be >= 0")
        need(self.workers >= 1, f"workers={self.workers}: must be >= 1")
        need(
            self.momentum is None or 0.0 <= self.momentum <= 1.0,
            f"momentum={self.momentum}: must be in [0, 1]",
        )
        need(0.0 < self.gamma <= 1.0, f"gamma={self.gamma}: must be in (0, 1]")
        need(0.0 <= self.gae_lambda <= 1.0, f"gae_lambda={self.gae_lambda}: must be in [0, 1]")
        need(self.step_size > 0, f"step_size={self.step_size}: must be > 0")
        need(self.size >= 16, f"size={self.size}: must be >= 16 pixels")
        need(self.render_quality in ("auto", "fast", "full"), f"render_quality={self.render_quality!r}")
        need(
            self.lam0 >= 0 and 0 <= self.lam1 <= 1,
            f"lam0={self.lam0}, lam1={self.lam1}: need lam0 >= 0, 0 <= lam1 <= 1",
        )
        need(self.num_demos is None or self.num_demos >= 1, f"num_demos={self.num_demos}: must be >= 1")
        need(self.horizon is None or self.horizon >= 1, f"horizon={self.horizon}: must be >= 1")
        need(self.reward in ("paper", "v0", "dense"), f"reward={self.reward!r}: use 'paper', 'v0' or 'dense'")
        need(self.bc_epochs >= 0, f"bc_epochs={self.bc_epochs}: must be >= 0")
        if errs:
            raise ValueError("invalid training config: " + "; ".join(errs))

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}")
        d = dict(d)
        for k in ("policy_hidden", "vf_hidden"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        return cls.from_json(json.loads(Path(path).read_text())["train"])
