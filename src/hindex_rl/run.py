"""The training loop: BC -> (sample -> advantages -> DAPG step -> value fit -> eval -> log -> checkpoint)."""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from hindex_repr.serialization import flatten_optimizer, unflatten_optimizer

from . import checkpoint
from .algos import (
    GaussianMLPPolicy,
    ValueBaseline,
    behaviour_clone,
    dapg_update,
    demo_weight,
    discount_cumsum,
    gae,
)
from .config import TrainConfig
from .envs import make
from .envs.tasks import get_task
from .features import FeatureExtractor, cached_features, make_features
from .metrics import MetricsLog, plot_learning_curve
from .sampler import Sampler


class TrainingDiverged(RuntimeError):
    """A NaN/inf appeared in a loss or in the parameters."""


@dataclass
class DemoData:
    obs: np.ndarray
    act: np.ndarray


def _seeds(cfg: TrainConfig, iteration: int, n: int) -> list[int]:
    return [cfg.seed * 1_000_003 + iteration * 10_007 + i for i in range(n)]


class Trainer:
    """One DAPG run writing into ``out``: config.json, metrics.csv, checkpoint, plots."""

    def __init__(self, cfg: TrainConfig, out: str | Path, *, progress: bool = True, load_demos: bool = True) -> None:
        self.cfg = cfg.resolved()
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.spec = get_task(self.cfg.task)
        torch.manual_seed(self.cfg.seed)
        device = self.cfg.device or ("cuda" if torch.cuda.is_available() else "cpu")
        weights = None if self.cfg.weights == "random" else self.cfg.weights
        self.features: FeatureExtractor = make_features(
            self.cfg.obs,
            state_dim=self.spec.state_dim,
            weights=weights,
            adapter=self.cfg.adapter,
            momentum=self.cfg.momentum or 0.0,
            device=device,
            dtype=torch.bfloat16 if self.cfg.bf16 else torch.float32,
            task=self.cfg.task,
        )
        self.obs_mode = "state" if self.cfg.obs == "state" else "pixels"
        self.env_kwargs = {
            "width": self.cfg.size,
            "height": self.cfg.size,
            "quality": self.cfg.render_quality,
            "camera": self.cfg.camera,
            "max_episode_steps": self.cfg.horizon,
            "reward": self.cfg.reward,
        }
        self.sampler = Sampler(
            self.cfg.task,
            self.features,
            obs_mode=self.obs_mode,
            workers=self.cfg.workers,
            env_kwargs=self.env_kwargs,
        )
        # Without demos (evaluating a checkpoint) the transforms and log-std come from the checkpoint.
        self.demos = self._demo_data() if load_demos else None
        init_log_std = (
            np.maximum(np.log(self.demos.act.std(0) + 1e-8), self.cfg.min_log_std) if self.demos is not None else 0.0
        )
        self.policy = GaussianMLPPolicy(
            self.features.dim,
            self.spec.act_dim,
            self.cfg.policy_hidden,
            init_log_std=init_log_std,
            min_log_std=self.cfg.min_log_std,
        )
        if self.demos is not None:
            self.policy.set_transforms(self.demos.obs, self.demos.act)
        self.baseline = ValueBaseline(
            self.features.dim,
            self.cfg.vf_hidden,
            lr=self.cfg.vf_lr,
            weight_decay=self.cfg.vf_weight_decay,
            batch_size=self.cfg.vf_batch_size,
            epochs=self.cfg.vf_epochs,
        )
        self.noise = torch.Generator().manual_seed(self.cfg.seed + 1)
        self.iteration = -1  # -1: nothing done; 0: BC done
        self.env_steps = 0
        self.wall = 0.0
        self._write_config()

    # --- setup -----------------------------------------------------------------------------

    def _demo_data(self) -> DemoData:
        from hindex_repr import hindex_home

        from . import demos as demo_lib
        from .envs.gl import backend_in_use

        ds = demo_lib.load(self.cfg.task, self.cfg.demos)
        chosen = ds.demos[: self.cfg.num_demos] if self.cfg.num_demos else ds.demos
        if self.obs_mode == "state":
            # As the released code does: observations come from replaying each demo in this
            # env, not from the stored ones (the human door demos' stored first states do not
            # match their initial-state dicts).
            env = make(self.cfg.task, obs="state", max_episode_steps=max(len(d) for d in chosen))
            try:
                eps = [demo_lib.replay(self.cfg.task, d, render=False, env=env) for d in chosen]
            finally:
                env.close()
            return DemoData(
                np.concatenate([e.states[: len(e.actions)] for e in eps]).astype(np.float32),
                np.concatenate([e.actions for e in eps]).astype(np.float32),
            )

        def produce():
            subset = demo_lib.DemoSet(ds.task, ds.source, list(chosen), ds.path, ds.sha256)
            eps = demo_lib.render_demos(
                subset,
                camera=self.cfg.camera,
                size=self.cfg.size,
                quality=self.cfg.render_quality,
                progress=self.progress,
            )
            n = [len(e.actions) for e in eps]  # frame t is the observation before action t
            return (
                [e.frames[:k] for e, k in zip(eps, n, strict=True)],
                [e.proprio[:k] for e, k in zip(eps, n, strict=True)],
                [e.actions for e in eps],
            )

        key = {
            "task": self.cfg.task,
            "demo_sha256": ds.sha256,
            "num_demos": len(chosen),
            "camera": self.cfg.camera,
            "size": self.cfg.size,
            "quality": self.cfg.render_quality,
            "gl": backend_in_use(),
        }
        feats, acts = cached_features(self.features, key, hindex_home() / "features", produce)
        return DemoData(np.concatenate(feats).astype(np.float32), np.concatenate(acts).astype(np.float32))

    def _write_config(self) -> None:
        from hindex_repr import __version__
        from hindex_repr.serialization import atomic_write_json

        probe = self.sampler.envs.call("config")[0] if hasattr(self.sampler.envs, "call") else {}
        atomic_write_json(
            self.out / "config.json",
            {
                "train": self.cfg.to_json(),
                "env": probe,
                "features": self.features.identity(),
                "hindex_version": __version__,
                "demo_samples": len(self.demos.obs) if self.demos is not None else None,
            },
        )

    # --- evaluation ------------------------------------------------------------------------

    def evaluate(self, episodes: int | None = None) -> tuple[float, float]:
        n = self.cfg.eval_episodes if episodes is None else episodes
        if n == 0:
            return float("nan"), float("nan")
        with self.features.paused():
            trajs, _ = self.sampler.sample(self.policy, [self.cfg.eval_seed + i for i in range(n)], noise=None)
        return float(np.mean([t.rewards.sum() for t in trajs])), float(np.mean([t.success for t in trajs]))

    # --- phases ----------------------------------------------------------------------------

    def behaviour_cloning(self) -> dict:
        t0 = time.perf_counter()
        g = torch.Generator().manual_seed(self.cfg.seed + 2)
        losses = behaviour_clone(
            self.policy,
            self.demos.obs,
            self.demos.act,
            epochs=self.cfg.bc_epochs,
            batch_size=self.cfg.bc_batch_size,
            lr=self.cfg.bc_lr,
            generator=g,
        )
        self._check_finite("behaviour cloning", losses[-1] if losses else 0.0)
        t1 = time.perf_counter()
        ret, succ = self.evaluate()
        self.wall += time.perf_counter() - t0
        self.iteration = 0
        return {
            "iteration": 0,
            "env_steps": 0,
            "eval_return": ret,
            "eval_success": succ,
            "wall_s": round(self.wall, 3),
            "bc_loss": losses[-1] if losses else float("nan"),
            "t_update": t1 - t0,
            "t_eval": time.perf_counter() - t1,
        }

    def rl_iteration(self) -> dict:
        k = self.iteration  # 0-based DAPG iteration index
        t0 = time.perf_counter()
        trajs, times = self.sampler.sample(self.policy, _seeds(self.cfg, k, self.cfg.trajectories), noise=self.noise)
        t1 = time.perf_counter()
        advs, rets = [], []
        for tr in trajs:
            values = self.baseline.predict(tr.obs)
            advs.append(gae(tr.rewards, values, self.cfg.gamma, self.cfg.gae_lambda, tr.terminated))
            rets.append(discount_cumsum(tr.rewards, self.cfg.gamma))
        stats = dapg_update(
            self.policy,
            np.concatenate([t.obs for t in trajs]),
            np.concatenate([t.actions for t in trajs]),
            np.concatenate(advs),
            demo_obs=self.demos.obs,
            demo_act=self.demos.act,
            iteration=k,
            lam0=self.cfg.lam0,
            lam1=self.cfg.lam1,
            delta=self.cfg.step_size,
            cg_iters=self.cfg.cg_iters,
            damping=self.cfg.cg_damping,
        )
        self._check_finite("the DAPG step", stats.kl, stats.alpha)
        vf_loss = self.baseline.fit([t.obs for t in trajs], rets)
        self._check_finite("the value-function fit", vf_loss)
        t2 = time.perf_counter()
        ret, succ = self.evaluate()
        t3 = time.perf_counter()
        self.env_steps += times.steps
        self.wall += t3 - t0
        self.iteration = k + 1
        return {
            "iteration": k + 1,
            "env_steps": self.env_steps,
            "eval_return": ret,
            "eval_success": succ,
            "wall_s": round(self.wall, 3),
            "train_return": float(np.mean([t.rewards.sum() for t in trajs])),
            "train_success": float(np.mean([t.success for t in trajs])),
            "kl": stats.kl,
            "alpha": stats.alpha,
            "demo_weight": demo_weight(k, self.cfg.lam0, self.cfg.lam1),
            "vf_loss": vf_loss,
            "t_env": times.env,
            "t_features": times.features,
            "t_policy": times.policy,
            "t_update": t2 - t1,
            "t_eval": t3 - t2,
            "env_steps_per_s": times.steps / max(t1 - t0, 1e-9),
        }

    def _check_finite(self, where: str, *values: float) -> None:
        bad_val = [v for v in values if not math.isfinite(v)]
        bad_par = [
            n
            for n, p in [*self.policy.named_parameters(), *self.baseline.named_parameters()]
            if not torch.isfinite(p).all()
        ]
        if bad_val or bad_par:
            raise TrainingDiverged(
                f"non-finite values after {where} at iteration {self.iteration + 1}: losses/stats "
                f"{bad_val}, parameters {bad_par[:5]}. The last good checkpoint is kept at "
                f"{self.out / 'checkpoint.safetensors'}; lower --step-size or check the inputs."
            )

    # --- checkpoints -----------------------------------------------------------------------

    def save(self) -> Path:
        tensors = {f"policy.{k}": v for k, v in self.policy.state_dict().items()}
        tensors |= {f"baseline.{k}": v for k, v in self.baseline.net.state_dict().items()}
        opt_t, opt_meta = flatten_optimizer(self.baseline.optimizer, "vf_opt")
        tensors |= opt_t
        tensors |= {f"features.{k}": v for k, v in self.features.state_dict().items()}
        tensors["rng.torch"] = torch.get_rng_state()
        tensors["rng.noise"] = self.noise.get_state()
        state = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_s": self.wall,
            "vf_opt": opt_meta,
            "config": self.cfg.to_json(),
        }
        return checkpoint.save(self.out / "checkpoint.safetensors", tensors, state)

    def restore(self, path: Path | None = None) -> None:
        tensors, state = checkpoint.load(path or self.out / "checkpoint.safetensors")
        if state["config"]["task"] != self.cfg.task or state["config"]["obs"] != self.cfg.obs:
            raise ValueError(
                f"checkpoint is for task {state['config']['task']!r} / obs "
                f"{state['config']['obs']!r}, not {self.cfg.task!r} / {self.cfg.obs!r}"
            )

        def part(prefix: str) -> dict[str, torch.Tensor]:
            return {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}

        self.policy.load_state_dict(part("policy"))
        self.baseline.net.load_state_dict(part("baseline"))
        unflatten_optimizer(self.baseline.optimizer, tensors, state["vf_opt"], "vf_opt")
        self.features.load_state_dict(part("features"))
        torch.set_rng_state(tensors["rng.torch"])
        self.noise.set_state(tensors["rng.noise"])
        self.iteration, self.env_steps, self.wall = state["iteration"], state["env_steps"], state["wall_s"]

    # --- the whole run ---------------------------------------------------------------------

    def run(self, *, resume: bool = False, bc_only: bool = False) -> Path:
        ckpt = self.out / "checkpoint.safetensors"
        if resume and ckpt.is_file():
            self.restore(ckpt)
        log = MetricsLog(self.out, resume_iteration=self.iteration if resume and self.iteration >= 0 else None)
        total = 0 if bc_only else self.cfg.iterations
        bar = tqdm(
            total=total,
            initial=max(self.iteration, 0),
            desc=f"DAPG {self.cfg.task} {self.cfg.obs}",
            unit="it",
            disable=not self.progress,
        )
        try:
            if self.iteration < 0:
                row = self.behaviour_cloning()
                log.log(row)
                self.save()
                bar.set_postfix(bc_success=f"{row['eval_success']:.2f}")
            while not bc_only and self.iteration < self.cfg.iterations:
                row = self.rl_iteration()
                log.log(row)
                self.save()
                bar.update(1)
                bar.set_postfix(
                    success=f"{row['eval_success']:.2f}",
                    ret=f"{row['eval_return']:.1f}",
                    steps_per_s=f"{row['env_steps_per_s']:.0f}",
                )
        finally:
            bar.close()
            log.close()
            self.sampler.close()
        plot_learning_curve(
            self.out / "metrics.csv", self.out / "learning_curve.png", f"{self.cfg.task} ({self.cfg.obs})"
        )
        (self.out / "DONE.json").write_text(json.dumps({"iteration": self.iteration}))
        return self.out / "metrics.csv"


def train(
    cfg: TrainConfig, out: str | Path, *, resume: bool = False, bc_only: bool = False, progress: bool = True
) -> Path:
    """Run (or resume) DAPG as configured; returns the path of ``metrics.csv``."""
    return Trainer(cfg, out, progress=progress).run(resume=resume, bc_only=bc_only)
