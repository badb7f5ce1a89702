"""The training loop: BC -> (sample -> advantages -> DAPG step -> value fit -> eval -> log -> checkpoint).

A run writes a run folder of the house contract (``hindex_repr.rundir``): ``config.json``
(resolved config, env and feature fingerprints, library version and commit),
``metrics.csv`` (``hindex_rl.metrics.COLUMNS``), ``checkpoint.safetensors`` every iteration,
``learning_curve.png`` and, last, ``DONE.json``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from hindex_repr.errors import DataError, HindexError
from hindex_repr.hardware import check_device
from hindex_repr.io import hindex_home
from hindex_repr.rundir import CHECKPOINT, METRICS, RunDir, StartMode, check_writable, read_metrics
from hindex_repr.tensors import flatten_optimizer, unflatten_optimizer

from . import simcheck
from .agent import build_features, build_policy, load_agent_state, policy_state
from .algos import ValueBaseline, behaviour_clone, dapg_update, demo_weight, discount_cumsum, gae
from .allocator import keep_freed_memory, release_freed_memory
from .config import TrainConfig, execution_keys
from .demo_cache import demo_cache_alias
from .features import cached_features, weights_label
from .metrics import COLUMNS, RowLog, TensorBoardLog, plot_learning_curve
from .progress import PhaseLog
from .protocols import get_protocol
from .sampler import Sampler, ends_terminal, evaluate_policy_later
from .tasks.spec import TaskSpec

PHASES = ("start", "demos", "bc", "eval", "rl", "save", "finish")
"""The phases a run's wall time is split into (``Trainer.phase_s``; ``DONE.json``'s ``phases_s``): the
cost model's (``hindex_rl.bench.estimate.Estimate.phases``) and ``save``, the checkpoints."""

KIND = "rl"
"""The run kind RL runs record in ``config.json`` and their checkpoint format."""


class TrainingDiverged(HindexError, RuntimeError):
    """A NaN/inf appeared in a loss or in the parameters."""


@dataclass
class DemoData:
    """Demo policy inputs (features of the replayed observations) and actions."""

    obs: np.ndarray
    act: np.ndarray


RELEASE_BC_EVAL = 25
"""Episodes of the release's evaluation after BC (``eval_rollouts: 25`` in every H-InDex
stage3_RL/examples/config/*/*_dapg.yaml; ``e.evaluate_policy(policy, num_episodes=eval_rollouts)``)."""
RELEASE_BC_EVAL_SEED = 123
"""``RRL.evaluate_policy``'s default seed (stage3_RL/rrl/multicam.py)."""


def _stored_config(out: Path) -> dict | None:
    """The resolved config a run folder holds (upgraded), or None where there is none to read
    (``RunDir.start`` then says what is wrong with the folder)."""
    from hindex_repr.io import read_json
    from hindex_repr.rundir import CONFIG

    try:
        return TrainConfig.upgrade_json(read_json(out / CONFIG, what="run config").get("config", {}))
    except (HindexError, OSError, ValueError, TypeError):
        return None


def bc_evaluations(cfg: TrainConfig) -> list[int]:
    """The BC epochs after which a run evaluates its policy, in order: every ``bc_eval_every``-th
    epoch before the last (``learner='bc'`` only) and the last, always once. The trainer reads it
    to decide, the cost estimate to count what the trainer will do."""
    every = cfg.eval.bc_eval_every if cfg.learner == "bc" else 0
    last = cfg.algo.bc_epochs
    return [*(range(every, last, every) if every else ()), last]


def _seeds(cfg: TrainConfig, iteration: int, n: int) -> list[int]:
    return [cfg.seed * 1_000_003 + iteration * 10_007 + i for i in range(n)]


class Trainer:
    """One DAPG run writing into the run folder ``out``.

    ``mode``: ``"new"`` refuses a folder that holds a run; ``"resume"`` continues from its
    checkpoint (the stored config must match; only ``iterations``, ``workers``, ``env_groups``
    and ``device`` may change); ``"overwrite"`` replaces it. The folder is locked while the trainer lives.
    """

    def __init__(
        self, cfg: TrainConfig, out: str | Path, *, mode: StartMode = "new", progress: bool | PhaseLog = True
    ) -> None:
        self.cfg, self.spec = cfg.resolve()
        check_execution(self.cfg)  # a device or simulator this machine lacks: one line, before the folder is touched
        keep_freed_memory()  # an iteration's large buffers are reused, not page-faulted anew
        self.out = Path(out)
        self.phases = progress if isinstance(progress, PhaseLog) else None
        """Line progress (a sweep's trials), or None: then ``progress`` says whether bars show."""
        self.progress = progress is True
        self.phase_s: dict[str, float] = dict.fromkeys(PHASES, 0.0)
        """Seconds this process spent per phase of the cost model (``hindex_rl.bench.estimate``):
        recorded in ``DONE.json`` so a prediction can be set beside what each phase took."""
        t_start = time.perf_counter()
        # a resume may change an execution setting only where neither the stored run nor this one
        # depends on it (EMA-BN sees the worker layout: a packed run resumed exact would mix both)
        same = execution_keys(self.cfg)
        stored = _stored_config(self.out) if mode == "resume" else None
        if stored is not None:
            same &= execution_keys(stored)
        self.rundir = RunDir.start(
            self.out,
            KIND,
            self.cfg.to_json(),
            mode=mode,
            resumable={"iterations", *same},
            hint="--resume or --overwrite",
            upgrade=TrainConfig.upgrade_json,
        )
        self.sampler: Sampler | None = None
        try:
            self._build()
        except BaseException:
            self.close(discard=True)
            raise
        self.phase_s["start"] = time.perf_counter() - t_start - self.phase_s["demos"]

    def _build(self) -> None:
        cfg = self.cfg
        # generated demos (and a pixel run's demo features) are cached there: fail before any work
        check_writable(hindex_home() / ("features" if cfg.obs != "state" else "data"), flag="$HINDEX_HOME")
        self.env_kwargs = cfg.env_kwargs()
        # before anything costly: a drifted simulator warns (or, --strict-sim, refuses) here
        self.simulation = simcheck.run_fingerprint(self.spec, self.env_kwargs, pixels=cfg.obs != "state")
        simcheck.enforce(self.simulation, strict=cfg.execution.strict_sim, where=f"{self.out.name}: ")
        self._phase("loading the encoder and starting env workers", cfg.execution.workers, "workers")
        torch.manual_seed(cfg.seed)
        self.features = build_features(cfg, self.spec)
        from .envs.simulators import get_simulator

        # a simulator whose worlds live on a device (MuJoCo Warp) gets the run's, not its own default
        on_device = cfg.execution.device and get_simulator(cfg.env.sim).device_worlds
        self.sampler = Sampler(
            self.spec,
            self.features,
            workers=cfg.execution.workers,
            groups=cfg.execution.env_groups,
            env_kwargs=self.env_kwargs | ({"device": cfg.execution.device} if on_device else {}),
            history=cfg.encoder.frame_history,
            ema_streams=(cfg.ema.ema_streams or 0) if cfg.ema.ema_updates == "release" else 0,
        )
        self.input_dim = self.sampler.history.out_dim
        """The policy's (and value baseline's) input size: features, FLARE-fused over frame_history."""
        self.alt_success: dict[str, float] = {}
        self.demos = self._demo_data()
        self.policy = build_policy(cfg, self.spec, self.input_dim, demo_actions=self.demos.act)
        self.policy.set_transforms(self.demos.obs, self.demos.act)
        self.baseline = ValueBaseline(
            self.input_dim,
            cfg.algo.vf_hidden,
            lr=cfg.algo.vf_lr,
            weight_decay=cfg.algo.vf_weight_decay,
            batch_size=cfg.algo.vf_batch_size,
            epochs=cfg.algo.vf_epochs,
        )
        self.noise = torch.Generator().manual_seed(cfg.seed + 1)
        self.iteration = -1  # -1: nothing done; 0: BC done
        self.env_steps = 0
        self.wall = 0.0
        protocol = {}
        if cfg.protocol:
            protocol = {"protocol": get_protocol(cfg.protocol).to_json()}
        self.rundir.write_config(
            cfg.to_json(),
            **protocol,
            task=self.spec.summary(),
            env=self.sampler.env_config(),
            simulation=self.simulation,
            features=self.features.fingerprint(),
            demo_samples=len(self.demos.obs),
            # the release's EMA-BN streams: 'exact' (workers <= ema_streams) or 'packed' (more worlds)
            **({"ema_schedule": self.sampler.schedule} if self.sampler.ema_streams else {}),
        )

    def close(self, *, discard: bool = False) -> None:
        """Stop the env workers and release the run folder (``discard``: see ``RunDir.close``)."""
        if self.sampler is not None:
            self.sampler.close()
            self.sampler = None
        self.rundir.close(discard=discard)
        release_freed_memory()

    # --- setup -----------------------------------------------------------------------------

    def _demo_data(self) -> DemoData:
        """The demos as the policy sees them (``_load_demo_data``), their seconds in ``phase_s``."""
        with self._timed("demos"):
            return self._load_demo_data()

    @contextlib.contextmanager
    def _timed(self, phase: str) -> Iterator[None]:
        """Add the block's seconds to ``phase_s[phase]``, however it ends."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.phase_s[phase] += time.perf_counter() - t0

    def _load_demo_data(self) -> DemoData:
        from . import demos as demo_lib
        from .envs import make
        from .envs.gl import backend_in_use

        cfg = self.cfg
        self._phase("loading demos", cfg.demo.num_demos, "demos")
        scene = cfg.demo_env_kwargs()
        ds = demo_lib.load(
            self.spec,
            cfg.demo.demos,
            construction=cfg.demo.demo_construction,
            seed=cfg.seed,
            count=cfg.demo.num_demos,
            **scene,
        )
        chosen = [d.head(cfg.demo.demo_steps) for d in ds.demos[: cfg.demo.num_demos]]
        if not chosen or any(len(d) == 0 for d in chosen):
            raise DataError(f"demo file {ds.path} has no usable demos ({len(chosen)} demos, some may be empty)")
        if self.features.obs_mode == "state":
            # As the released code does: observations come from replaying each demo in this
            # env, not from the stored ones (the human door demos' stored first states do not
            # match their initial-state dicts).
            env = make(self.spec, obs="state", max_episode_steps=max(len(d) for d in chosen), **scene)
            try:
                eps = [demo_lib.replay(self.spec, d, render=False, env=env) for d in chosen]
            finally:
                env.close()
            return DemoData(
                np.concatenate([e.states[: len(e.actions)] for e in eps]).astype(np.float32),
                np.concatenate([e.actions for e in eps]).astype(np.float32),
            )

        release = cfg.ema.ema_updates == "release" and bool(cfg.ema.ema_streams) and self.features.adaptive
        legacy = cfg.ema.ema_updates == "release" and not cfg.ema.ema_streams  # runs made before the streams (0)

        def produce():
            subset = demo_lib.DemoSet(ds.task, ds.source, list(chosen), ds.path, ds.sha256)
            self._phase("rendering demos", len(chosen), "demos")
            eps = demo_lib.render_demos(
                subset,
                cameras=cfg.env.cameras,
                size=cfg.env.size,
                quality=cfg.env.render_quality,
                progress=self.progress,
                # --sim warp: demo frames from the ray tracer too; --visuals / --proprio as the run sees them
                env_kwargs=scene | cfg.sim_kwargs() | cfg.render_kwargs(),
                on_demo=lambda done, _: self._done(done),
            )
            self._phase("encoding demo frames", len(chosen), "demos")
            obs = []
            for e in eps:
                # frame t is the observation before action t; the release's timing also encodes the
                # frame after the last action (an EMA update whose features are dropped)
                k = len(e.actions) + (1 if release else 0)
                obs.append({**{key: v[:k] for key, v in e.views().items()}, "proprio": e.proprio[:k]})
            return obs, [e.actions for e in eps]

        key = {
            "task": self.spec.name,
            "demo_sha256": ds.sha256,
            "num_demos": len(chosen),
            "cameras": list(cfg.env.cameras),
            "size": cfg.env.size,
            "quality": cfg.env.render_quality,
            "gl": backend_in_use(),
            "construction": cfg.demo.demo_construction,
            **scene,
            **cfg.sim_kwargs(),
            **cfg.render_kwargs(),  # old entries (gymnasium-robotics' looks) stay valid
            **(
                {"demo_steps": cfg.demo.demo_steps} if cfg.demo.demo_steps is not None else {}
            ),  # old entries stay valid
        }
        feats, acts = cached_features(
            self.features, key, hindex_home() / "features", produce, update_stats=release or legacy,
            sequential=release,
            on_episode=lambda done, _: self._done(done), lengths=[len(d) for d in chosen],
            alias=demo_cache_alias(cfg),
        )  # fmt: skip
        feats = [self.sampler.history.episode(f) for f in feats]  # per episode: windows never cross demos
        return DemoData(np.concatenate(feats).astype(np.float32), np.concatenate(acts).astype(np.float32))

    # --- evaluation ------------------------------------------------------------------------

    def evaluate(self, episodes: int | None = None) -> tuple[float, float]:
        """(mean return, success rate) of the mean action on the fixed evaluation seeds.

        The success rates under the task's alternative rules land in ``self.alt_success``
        (``eval_success_<name>`` columns)."""
        return self.evaluate_later(episodes)()

    def evaluate_later(self, episodes: int | None = None) -> Callable[[], tuple[float, float]]:
        """``evaluate``, started now where the state rollout workers run it in their processes
        (the DAPG iteration fits its value baseline meanwhile); calling the result collects it.
        The policy must not change before then."""
        n = self.cfg.eval.eval_episodes if episodes is None else episodes
        seeds = self.cfg.eval_seeds(n)
        pending = evaluate_policy_later(
            self.sampler, self.policy, seeds, pause=self.cfg.ema.ema_updates != "release",
            on_episodes=lambda done, total: self._note(f"evaluating {done}/{total} episodes"),
        )  # fmt: skip

        def collect() -> tuple[float, float]:
            ret, succ, trajs = pending()
            self.alt_success = {
                f"eval_success_{name}": float(np.mean([t.alt_success[name] for t in trajs])) if trajs else float("nan")
                for name in self.spec.alt_goals
            }
            return ret, succ

        return collect

    def evaluate_after_bc(self) -> tuple[float, float]:
        """The release's evaluation after BC under its EMA-BN timing (``Sampler.sample_main_process``):
        ``RELEASE_BC_EVAL`` episodes in the main process, whose updates stay in the statistics every
        later sampling call starts from. Episode i resets with seed 123 + i (the release seeds one
        generator with 123; a seed gives another initial state here anyway)."""
        seeds = [RELEASE_BC_EVAL_SEED + i for i in range(RELEASE_BC_EVAL)]
        trajs, _ = self.sampler.sample_main_process(
            self.policy, seeds, on_episodes=lambda done, total: self._note(f"evaluating {done}/{total} episodes")
        )
        self.alt_success = {
            f"eval_success_{name}": float(np.mean([t.alt_success[name] for t in trajs])) for name in self.spec.alt_goals
        }
        return float(np.mean([t.rewards.sum() for t in trajs])), float(np.mean([t.success for t in trajs]))

    # --- progress lines (a sweep's trials) ---------------------------------------------------

    def _phase(self, phase: str, total: int, unit: str) -> None:
        if self.phases is not None:
            self.phases.start(phase, total, unit)

    def _done(self, done: int, note: str = "") -> None:
        if self.phases is not None:
            self.phases.update(done, note)

    def _note(self, note: str) -> None:
        """Progress inside the current phase's unit (an iteration's episodes)."""
        if self.phases is not None:
            self.phases.update(self.phases.done, note)

    # --- phases ----------------------------------------------------------------------------

    def behaviour_cloning(self, log=None) -> dict:
        """BC on the demos, then an evaluation (row ``iteration`` 0). With ``learner='bc'`` and
        ``bc_eval_every = k``, also an evaluation after every k-th epoch, each logged through
        ``log(row)`` with ``iteration`` = epochs trained; the last row is returned."""
        cfg = self.cfg
        t0 = time.perf_counter()
        g = torch.Generator().manual_seed(cfg.seed + 2)
        every = cfg.eval.bc_eval_every if cfg.learner == "bc" else 0
        last_epoch = cfg.algo.bc_epochs
        midway = set(bc_evaluations(cfg)[:-1])  # the last epoch's evaluation is the final row's
        rows: list[dict] = []

        def row(epochs: int, loss: float, t_update: float, *, last: bool = False) -> dict:
            t1 = time.perf_counter()
            release = last and cfg.learner == "dapg" and self.sampler.ema_streams > 0
            ret, succ = self.evaluate_after_bc() if release else self.evaluate()
            return {
                "iteration": epochs if every else 0,
                "env_steps": 0,
                "eval_return": ret,
                "eval_success": succ,
                **self.alt_success,
                "bc_loss": loss,
                "t_update": t_update,
                "t_eval": time.perf_counter() - t1,
            }

        self._phase("behaviour cloning", last_epoch, "epochs")

        def on_epoch(epochs: int, loss: float) -> None:
            self._done(epochs, f"loss {loss:.4g}")
            if epochs in midway:
                self._check_finite("behaviour cloning", loss)
                r = row(epochs, loss, time.perf_counter() - t0)
                r["wall_s"] = round(self.wall + time.perf_counter() - t0, 3)
                rows.append(r)
                if log is not None:
                    log(r)

        losses = behaviour_clone(
            self.policy,
            self.demos.obs,
            self.demos.act,
            epochs=cfg.algo.bc_epochs,
            batch_size=cfg.algo.bc_batch_size,
            lr=cfg.algo.bc_lr,
            generator=g,
            minibatches=cfg.algo.minibatches,
            on_epoch=on_epoch,
        )
        loss = losses[-1] if losses else float("nan")
        self._check_finite("behaviour cloning", losses[-1] if losses else 0.0)
        final = row(last_epoch, loss, time.perf_counter() - t0 - sum(r["t_eval"] for r in rows), last=True)
        self.wall += time.perf_counter() - t0
        evals = sum(r["t_eval"] for r in rows) + final["t_eval"]
        self.phase_s["eval"] += evals
        self.phase_s["bc"] += time.perf_counter() - t0 - evals
        final["wall_s"] = round(self.wall, 3)
        self.iteration = final["iteration"]
        return final

    def rl_iteration(self) -> dict:
        k = self.iteration  # 0-based DAPG iteration index
        t0 = time.perf_counter()
        trajs, times = self.sampler.sample(
            self.policy, _seeds(self.cfg, k, self.cfg.algo.trajectories), noise=self.noise,
            on_episodes=lambda done, total: self._note(f"iteration {k + 1}: sampled {done}/{total} episodes"),
        )  # fmt: skip
        t1 = time.perf_counter()
        advs, rets = [], []
        for tr in trajs:
            values = self.baseline.predict(tr.obs)
            terminal = ends_terminal(tr, self.cfg.algo.time_limit)
            advs.append(gae(tr.rewards, values, self.cfg.algo.gamma, self.cfg.algo.gae_lambda, terminal))
            rets.append(discount_cumsum(tr.rewards, self.cfg.algo.gamma))
        stats = dapg_update(
            self.policy,
            np.concatenate([t.obs for t in trajs]),
            np.concatenate([t.actions for t in trajs]),
            np.concatenate(advs),
            demo_obs=self.demos.obs,
            demo_act=self.demos.act,
            iteration=k,
            lam0=self.cfg.algo.lam0,
            lam1=self.cfg.algo.lam1,
            delta=self.cfg.algo.step_size,
            cg_iters=self.cfg.algo.cg_iters,
            damping=self.cfg.algo.cg_damping,
            cg_warm_start=self.cfg.algo.cg_warm_start,
        )
        self._check_finite("the DAPG step", stats.kl, stats.alpha)
        # the evaluation needs only the stepped policy: state rollout workers run it while this
        # process fits the value baseline (t_eval is then what is left to wait for)
        t_started = time.perf_counter()
        evaluation = self.evaluate_later()
        # with no worker processes to run it apart, the evaluation ran as it was started: its time is the evaluation's
        started = time.perf_counter() - t_started
        vf_loss = self.baseline.fit([t.obs for t in trajs], rets, minibatches=self.cfg.algo.minibatches)
        self._check_finite("the value-function fit", vf_loss)
        t2 = time.perf_counter()
        ret, succ = evaluation()
        t3 = time.perf_counter()
        self.env_steps += times.steps
        self.wall += t3 - t0
        self.phase_s["rl"] += t2 - t0 - started
        self.phase_s["eval"] += t3 - t2 + started
        self.iteration = k + 1
        return {
            "iteration": k + 1,
            "env_steps": self.env_steps,
            "eval_return": ret,
            "eval_success": succ,
            **self.alt_success,
            "wall_s": round(self.wall, 3),
            "train_return": float(np.mean([t.rewards.sum() for t in trajs])),
            "train_success": float(np.mean([t.success for t in trajs])),
            "kl": stats.kl,
            "alpha": stats.alpha,
            "demo_weight": demo_weight(k, self.cfg.algo.lam0, self.cfg.algo.lam1),
            "vf_loss": vf_loss,
            "t_env": times.env,
            "t_features": times.features,
            "t_policy": times.policy,
            "t_update": t2 - t1 - started,
            "t_eval": t3 - t2 + started,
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
            kept = (
                f"the last good checkpoint (iteration {self.iteration}) is {self.out / CHECKPOINT}"
                if self.rundir.has_checkpoint
                else "no checkpoint was written yet"
            )
            raise TrainingDiverged(
                f"non-finite values after {where} at iteration {self.iteration + 1}: losses/stats "
                f"{bad_val}, parameters {bad_par[:5]}; {kept}. Lower --step-size or check the inputs."
            )

    # --- checkpoints -----------------------------------------------------------------------

    def save(self) -> Path:
        with self._timed("save"):
            return self._save()

    def _save(self) -> Path:
        tensors = policy_state(self.policy, self.features)
        tensors |= {f"baseline.{k}": v for k, v in self.baseline.net.state_dict().items()}
        opt_t, opt_meta = flatten_optimizer(self.baseline.optimizer, "vf_opt")
        tensors |= opt_t
        tensors["rng.torch"] = torch.get_rng_state()
        tensors["rng.noise"] = self.noise.get_state()
        state = {
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_s": self.wall,
            "vf_opt": opt_meta,
            "config": self.cfg.to_json(),
        }
        return self.rundir.save_checkpoint(tensors, state)

    def restore(self) -> None:
        tensors, state = self.rundir.load_checkpoint()
        load_agent_state(self.policy, self.features, tensors)
        self.baseline.net.load_state_dict({k[9:]: v for k, v in tensors.items() if k.startswith("baseline.")})
        unflatten_optimizer(self.baseline.optimizer, tensors, state["vf_opt"], "vf_opt")
        torch.set_rng_state(tensors["rng.torch"])
        self.noise.set_state(tensors["rng.noise"])
        self.iteration, self.env_steps, self.wall = state["iteration"], state["env_steps"], state["wall_s"]

    def _phase_seconds(self, finish: float) -> dict[str, float]:
        """``phase_s`` with the run's end (learning curve) included, rounded for ``DONE.json``."""
        return {k: round(v, 3) for k, v in (self.phase_s | {"finish": finish}).items()}

    # --- the whole run ---------------------------------------------------------------------

    def run(self) -> Path:
        """BC (unless resumed past it), then DAPG to ``cfg.iterations`` (learner 'dapg'); returns
        metrics.csv.

        Denormal floats are flushed to zero while it runs: the value baseline's weight decay
        drives weights into the denormal range, where CPU arithmetic is ~100x slower (door's
        value fit took 2.5 s instead of 0.65 s by iteration 60). Values below 1.2e-38 become 0."""
        torch.set_flush_denormal(True)
        try:
            return self._run(self.cfg.learner == "bc")
        finally:
            torch.set_flush_denormal(False)
            self.close()

    def _run(self, bc_only: bool) -> Path:
        if self.rundir.resumed:
            self.restore()
        csv_log = self.rundir.metrics(
            COLUMNS + self.spec.alt_success_columns(), resume_iteration=self.iteration if self.rundir.resumed else None
        )
        log = RowLog(csv_log, TensorBoardLog(self.out / "tb"))
        total = 0 if bc_only else self.cfg.algo.iterations
        bar = tqdm(
            total=total,
            initial=max(self.iteration, 0),
            desc=f"DAPG {self.cfg.task} {self.cfg.obs}",
            unit="it",
            disable=not self.progress,
        )
        row: dict = {}
        try:
            if self.iteration < 0:
                row = self.behaviour_cloning(log=log.log)
                log.log(row)
                self.save()
                bar.set_postfix(bc_success=f"{row['eval_success']:.2f}")
            if not bc_only and self.iteration < self.cfg.algo.iterations:
                self._phase("DAPG", self.cfg.algo.iterations, "iterations")
                self._done(max(self.iteration, 0))
            while not bc_only and self.iteration < self.cfg.algo.iterations:
                row = self.rl_iteration()
                self._done(self.iteration, f"eval success {row['eval_success']:.2f}")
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
        t_finish = time.perf_counter()
        metrics = self.out / METRICS
        label = weights_label(self.features.fingerprint())
        title = f"{self.cfg.task}, {self.cfg.obs}, seed {self.cfg.seed}" + (
            f", {label}" if label not in ("none", "pretrained") else ""
        )
        plot_learning_curve(metrics, self.out / "learning_curve.png", title)

        last = read_metrics(metrics)[-1]
        self.rundir.finish(
            {
                "iteration": self.iteration,
                "env_steps": self.env_steps,
                "eval_return": last.get("eval_return"),
                "eval_success": last.get("eval_success"),
                "bc_only": bc_only,
                "phases_s": self._phase_seconds(time.perf_counter() - t_finish),
            }
        )
        return metrics


def env_kwargs(cfg: TrainConfig) -> dict:
    """``cfg.env_kwargs()`` (kept for callers of earlier versions)."""
    return cfg.env_kwargs()


def demo_env_kwargs(cfg: TrainConfig, spec: TaskSpec | None = None) -> dict:
    """``cfg.demo_env_kwargs()`` (kept for callers of earlier versions)."""
    return cfg.demo_env_kwargs()


def check_execution(cfg: TrainConfig) -> None:
    """Refuse, in one line, the execution choices this machine cannot honour, where a run starts and
    before its folder is touched: a device that is not a device or is absent here
    (``hindex_repr.hardware.check_device``), and ``--sim warp`` without the ``warp`` extra. A run
    never records a device or simulator it did not run on."""
    from .envs.simulators import get_simulator

    check_device(cfg.execution.device)
    require = get_simulator(cfg.env.sim).require
    if require is not None:
        require()


def train(
    cfg: TrainConfig,
    out: str | Path,
    *,
    mode: StartMode = "new",
    bc_only: bool = False,
    progress: bool | PhaseLog = True,
) -> Path:
    """Run (or resume, or overwrite) DAPG as configured; returns the path of ``metrics.csv``.

    ``bc_only`` is ``learner='bc'`` (what ``hindex-rl bc`` runs)."""
    if bc_only:
        cfg = dataclasses.replace(cfg, learner="bc")
    return Trainer(cfg, out, mode=mode, progress=progress).run()
