"""What a sweep will cost on this machine, before it runs: wall time, peak memory and disk per trial.

A short probe measures this machine for each distinct trial layout (the real sampler with the
trial's workers, rendering and encoder, a few steps; one demo frame rendered and encoded; one DAPG
update and one BC epoch on synthetic samples of the trial's sizes) in seconds, and the protocol's
budget turns the rates into a prediction:

    wall = start + demo steps x (replay [+ render + encode]) + BC epochs x demo samples x BC cost
           + evaluations x eval episodes x horizon x step + iterations x (trajectories x horizon
           x step + samples x update cost) + finish (the learning curve)

Peak memory is the probe's resident size plus the rendered demo frames held before encoding and
an iteration's buffers; disk is the checkpoint, the demo-feature cache entry and the logs.
``hindex-rl sweep --dry-run`` prints the table; a sweep stores each trial's prediction in
``sweep.json`` and the report sets it beside what the trial took.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import resource
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from hindex_repr.names import parse_encoder_name

from ..config import TrainConfig, obs_encoder
from ..demo_cache import demo_cache_key, demo_features_cached, release_ema

__all__ = ["demo_cache_key", "release_ema"]  # re-exported: they were defined here

PROBE_STATE_SAMPLES = 2000
"""Env steps a state probe samples at most (its rates do not depend on the budget's trajectories)."""
PROBE_STEPS = {"pixels": 8, "state": 200}
"""Steps per probe episode at most (the trial's horizon if shorter): pixels render every step; a
state episode runs long enough that its reset costs what it costs the trial (40-step episodes once
priced door's env step at 0.6-1.0 ms where its 200-step episodes took 0.45-0.53 ms)."""
PROBE_MIN_S = 0.25
"""A rate is timed over repeated calls until they add up to this long (at least 3), and the median
call is kept: one call of tens of milliseconds once varied 1.6-2.3x between two probes of a quiet VM."""
PROBE_DEMO_STEPS = 200
"""Steps of the trial's first demo a state probe replays, where its demo file is on disk."""
LOG_MB = 0.5
"""metrics.csv, learning_curve.png, config and TensorBoard events of a trial (measured: 0.1-0.4 MB)."""


@dataclass(frozen=True)
class Probe:
    """Rates measured on this machine for one trial layout (seconds)."""

    start_s: float
    """Sampler start: worker processes, envs, encoder load and conversion."""
    step_s: float
    """Sampler seconds per env step (all workers together), rendering and encoding included."""
    demo_frame_s: float
    """Replaying one demo step: rendering and encoding its frame too for pixel runs (whose
    features the cache keeps), the env step alone for state runs (replayed by every trial)."""
    update_s_per_sample: float
    """DAPG update (gradient, CG, value fit) per RL sample."""
    bc_s_per_sample: float
    """One BC epoch's cost per demo sample."""
    rss_mb: float
    """Peak resident memory of the probe's process tree (this process and its env workers)."""
    feature_dim: int
    frame_bytes: int
    """Bytes of one rendered observation (every camera) held before encoding (0 for state)."""
    probe_s: float
    """What the probe itself took."""
    finish_s: float = 0.0
    """A trial's end: its learning curve drawn and saved (a second or two of matplotlib)."""
    demo_load_s: float = 0.0
    """Reading the trial's demo file (and, for state runs, making the env that replays it): once
    per trial, whether or not its demo features are cached."""
    demo_gen_s_per_step: float = 0.0
    """Generating expert demos, per step of a rollout (the env and the expert policy), where the
    trial's demo file is not on disk yet (0 where it is, or is not generated): once per machine."""
    vf_s_per_sample: float = 0.0
    """The value fit's share of ``update_s_per_sample``."""
    rest_mb: float = 0.0
    """The resident size of the probe's process once the probe ended and its objects went (garbage
    collected, freed memory returned): what persists (imports, code, caches), not the layout's own."""
    eval_overlaps: bool = False
    """Evaluations run in the state rollout workers' processes: a DAPG iteration's evaluation
    overlaps its value fit (``Trainer.rl_iteration``), costing only what outlasts the fit."""


def layout_key(cfg: TrainConfig) -> tuple:
    """Trials with the same key run at the same rates (one probe each)."""
    keys = ("task", "obs", "workers", "env_groups", "size", "cameras", "render_quality", "weights", "adapter",
            "momentum", "ema_scope", "precision", "bf16", "encoder_backend", "frame_history", "policy_hidden",
            "device")  # fmt: skip
    d = cfg.to_json()
    return tuple(str(d.get(k)) for k in keys)


def _rss_mb() -> float:
    """This process's resident size now (Linux), else its peak (``ru_maxrss``: KiB on Linux)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize() / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _warm_seconds(fn: Any, *, min_s: float = PROBE_MIN_S, repeats: int = 3, most: int = 50) -> float:
    """Seconds ``fn()`` takes once warm: one untimed call, then the median of timed calls repeated
    until there are ``repeats`` and they add up to ``min_s`` (at most ``most``). The median, not the
    fastest: a trial runs at the machine's usual pace, not at its best moment."""
    fn()
    times: list[float] = []
    while len(times) < most and (len(times) < repeats or sum(times) < min_s):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def probe(cfg: TrainConfig) -> Probe:
    """Measure ``cfg``'s layout (a resolved config) on this machine."""
    from ..agent import build_features, build_policy
    from ..algos import ValueBaseline, behaviour_clone, dapg_update
    from ..sampler import Sampler
    from ..tasks import get_task

    t_all = time.perf_counter()
    resting_mb()  # an earlier probe's freed memory returned first: it is not this layout's
    spec = get_task(cfg.task)
    pixels = cfg.obs != "state"
    name = obs_encoder(cfg.obs)
    if name and parse_encoder_name(name).kind != "factory":
        # rates do not depend on the weights' values: probe with random ones, so a dry run needs no
        # download (a user's factory is built as it will run), and without the column's adapter (its
        # values change no rate, and one pinned to the official weights' digest refuses random ones)
        cfg = cfg.replace(weights="random", adapter=None)
    horizon = cfg.env.horizon or spec.horizon
    length = max(1, min(horizon, PROBE_STEPS["pixels" if pixels else "state"]))
    kw = cfg.env_kwargs() | {"max_episode_steps": length}
    t0 = time.perf_counter()
    with PeakMemory() as peak:  # this process and its env workers while they are all alive
        features = build_features(cfg, spec)
        sampler = Sampler(spec, features, workers=cfg.execution.workers, groups=cfg.execution.env_groups, env_kwargs=kw,
                          history=cfg.encoder.frame_history)  # fmt: skip
        in_dim = sampler.history.out_dim
        policy = build_policy(cfg, spec, in_dim)  # the trial's own network: width, activation, input norm
        # the probe measures rates, so its size never scales with the budget (--trajectories 1000000
        # once exhausted memory in a dry run): at most PROBE_STATE_SAMPLES steps, never fewer than the workers
        workers = cfg.execution.workers
        most = max(1, PROBE_STATE_SAMPLES // length)
        # a whole number of rounds per worker: 10 episodes on 8 workers left 3 of them idle
        # as many episodes as the trial samples at once (each in its own env: a BC trial's 1-episode
        # evaluation priced at a DAPG sampling call's 200 envs was once 1.6 GB for 0.9 GB)
        want = max(cfg.algo.trajectories, cfg.eval.eval_episodes) if cfg.learner == "dapg" else cfg.eval.eval_episodes
        n = workers if pixels else max(workers, -(-min(want, most) // workers) * workers)
        episodes = list(range(n))
        try:
            built = time.perf_counter() - t0
            t0 = time.perf_counter()
            _, warm = sampler.sample(policy, episodes[:workers], noise=None)  # warm-up: compile, caches
            warm_s = time.perf_counter() - t0
            noise = torch.Generator().manual_seed(0)
            per_step: list[float] = []
            while len(per_step) < 2 or (sum(per_step) * len(episodes) * length < PROBE_MIN_S and len(per_step) < 20):
                t0 = time.perf_counter()
                _, times = sampler.sample(policy, episodes, noise=noise)
                per_step.append((time.perf_counter() - t0) / max(times.steps, 1))
            step_s = float(np.median(per_step))
            # a trial's start: its sampler built, and what a first sampling call costs beyond its steps
            start = built + max(0.0, warm_s - warm.steps * step_s)
            # evaluations run in the state rollout workers' processes, beside the value fit, where
            # there are worker processes (one worker runs its rounds in this process, when submitted)
            overlapped = sampler.state is not None and sampler.state.in_background
            peak.sample()
        finally:
            sampler.close()
    from hindex_repr.errors import HindexError

    try:
        rates = _demo_rates(cfg, spec, features) if pixels else _state_demo_rates(cfg, spec)
    except (HindexError, OSError, KeyError, ValueError) as exc:  # the trial fails on it; the rest are priced
        import logging

        logging.getLogger(__name__).info("probe: %s's demos could not be read (%s); priced without them", cfg.task, exc)
        rates = (0.0, 0.0, 0, 0.0)
    demo_load_s, demo_frame_s, frame_bytes, gen_s = rates
    n = 2000
    rng = np.random.default_rng(0)
    x = rng.standard_normal((n, in_dim)).astype(np.float32)
    a = rng.standard_normal((n, spec.act_dim)).astype(np.float32)
    # the trial's demo term is over all its demo samples (up to the n synthetic rows here)
    d = max(1, min(n, cfg.demo.num_demos * demo_length(cfg)))
    # each timed once warm: a cold first call (allocator, thread pool, lazy init) once priced every
    # BC epoch at several times its cost (a quick state trial predicted at minutes ran in seconds)
    baseline = None
    update = vf = 0.0  # a BC trial makes no DAPG update: three of them once took a quick probe 30 s under load
    if cfg.learner == "dapg":
        adv = rng.standard_normal(n)
        step = _warm_seconds(lambda: dapg_update(policy, x, a, adv, demo_obs=x[:d], demo_act=a[:d], iteration=0,
                                                 cg_iters=cfg.algo.cg_iters)) / n  # fmt: skip
        baseline = ValueBaseline(in_dim, cfg.algo.vf_hidden, lr=cfg.algo.vf_lr, weight_decay=cfg.algo.vf_weight_decay,
                                 batch_size=cfg.algo.vf_batch_size, epochs=cfg.algo.vf_epochs)  # fmt: skip
        vf = _warm_seconds(lambda: baseline.fit([x], [rng.standard_normal(n)], minibatches=cfg.algo.minibatches)) / n
        update = step + vf
    bc = _warm_seconds(lambda: behaviour_clone(policy, x, a, epochs=1, batch_size=cfg.algo.bc_batch_size,
                                               minibatches=cfg.algo.minibatches)) / n  # fmt: skip
    # the resident size of the process tree at its largest, workers included: a child's ru_maxrss
    # counts the parent's pages at fork (any subprocess since import: 790 MB once, for in-process
    # workers), so it priced a quick state trial's 1.0 GB at 1.8 GB
    rss = max(peak.peak_mb, _rss_mb())
    finish = _warm_seconds(_draw_a_learning_curve, repeats=1, min_s=0.0)
    dim = features.features_dim
    # what stays once the probe's own objects are gone: the imports, the encoder's code, caches;
    # what a trial adds to a process that holds them already is the rest of the peak
    features = sampler = policy = baseline = x = a = None  # released before measuring what stays
    rest = resting_mb()
    return Probe(start, step_s, demo_frame_s, update, bc, rss, dim, frame_bytes,
                 time.perf_counter() - t_all, finish, demo_load_s, gen_s, vf, rest, overlapped)  # fmt: skip


def _load_demos(cfg: TrainConfig, spec: Any) -> tuple[Any, float, float]:
    """(the trial's demo set as the trainer reads it where its file is on disk already, else None;
    the seconds reading it took; seconds per step of an expert rollout for expert demos, 0.0 for any
    other source, which ``estimate_trials`` charges to the trials whose file is missing): the probe
    never generates nor downloads."""
    from .. import demos as demo_lib
    from ..demos.dataset import demo_file_lengths

    args = _demo_args(cfg)
    gen_s = _expert_step_s(spec, cfg.demo_env_kwargs()) if cfg.demo.demos == "expert" else 0.0
    if demo_file_lengths(spec, cfg.demo.demos, **args) is None:
        return None, 0.0, gen_s
    t0 = time.perf_counter()
    ds = demo_lib.load(spec, cfg.demo.demos, download=False, **args)
    return ds, time.perf_counter() - t0, gen_s


def _demo_args(cfg: TrainConfig) -> dict[str, Any]:
    """How ``cfg``'s trial reads its demos (``demos.load`` / ``demo_file_lengths`` keywords)."""
    return {"construction": cfg.demo.demo_construction, "seed": cfg.seed, "count": cfg.demo.num_demos,
            **cfg.demo_env_kwargs()}  # fmt: skip


def _demo_file_on_disk(cfg: TrainConfig) -> bool:
    """Whether the demo file ``cfg``'s trial reads exists already (nothing to generate)."""
    from ..demos.dataset import demo_file_lengths

    return demo_file_lengths(cfg.task, cfg.demo.demos, **_demo_args(cfg)) is not None


def _expert_step_s(spec: Any, scene: dict) -> float:
    """Seconds per step of an expert rollout (``demos.experts.generate``: one short episode, kept
    whatever its outcome, nothing written); 0.0 where the task has no expert at hand."""
    from ..demos.experts import ExpertPolicy, generate
    from ..demos.sets import DemosNotFoundError

    try:
        policy = ExpertPolicy.for_task(spec)
    except DemosNotFoundError:
        return 0.0
    kw = {"policy": policy, "keep_failures": True, "progress": False,
          "env_kwargs": spec.scene_kwargs(scene.get("scene", "demos"))}  # fmt: skip
    short, long = min(10, spec.horizon), min(PROBE_DEMO_STEPS // 4, spec.horizon)
    if long <= short:
        return _warm_seconds(lambda: generate(spec, 1, length=long, **kw), repeats=1, min_s=0.0) / long
    # each call makes its env (46 ms on door, against 16 ms for 50 steps): the difference of two
    # lengths is the steps' own cost
    t_short = _warm_seconds(lambda: generate(spec, 1, length=short, **kw), repeats=2, min_s=0.0)
    t_long = _warm_seconds(lambda: generate(spec, 1, length=long, **kw), repeats=2, min_s=0.0)
    return max(t_long - t_short, 0.0) / (long - short)


def _state_demo_rates(cfg: TrainConfig, spec: Any) -> tuple[float, float, int, float]:
    """(load, per replayed step, 0, per generated step): the trainer replays every demo in a state
    env (``demos.replay``), so the probe replays the trial's first demo (up to ``PROBE_DEMO_STEPS``
    steps) where its file is on disk, else the env stepped with zero actions (which cost less than
    a demo's contacts: 0.28-0.40 ms against 0.44-0.53 ms on door)."""
    from .. import demos as demo_lib
    from ..envs import make

    ds, load_s, gen_s = _load_demos(cfg, spec)
    t0 = time.perf_counter()
    env = make(spec, obs="state", max_episode_steps=PROBE_DEMO_STEPS, **cfg.demo_env_kwargs())
    load_s += time.perf_counter() - t0
    try:
        if ds is not None and ds.demos:
            demo = ds.demos[0].head(PROBE_DEMO_STEPS)
            ep = demo_lib.replay(spec, demo, render=False, env=env)  # warm
            t0 = time.perf_counter()
            ep = demo_lib.replay(spec, demo, render=False, env=env)
            return load_s, (time.perf_counter() - t0) / max(len(ep.actions), 1), 0, gen_s
        env.reset(seed=0)
        zero = np.zeros(spec.act_dim, np.float32)
        t0 = time.perf_counter()
        for _ in range(PROBE_DEMO_STEPS):
            env.step(zero)
        return load_s, (time.perf_counter() - t0) / PROBE_DEMO_STEPS, 0, gen_s
    finally:
        env.close()


def _demo_rates(cfg: TrainConfig, spec: Any, features: Any) -> tuple[float, float, int, float]:
    """(load, per demo step rendered and encoded, bytes of one rendered observation, per generated
    step) for a pixel trial."""
    from ..envs import make

    _, load_s, gen_s = _load_demos(cfg, spec)
    env = make(spec, "pixels", **{**cfg.env_kwargs(), **spec.scene_kwargs(cfg.scene("demos"))})
    try:
        obs, _ = env.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(3):
            obs, *_ = env.step(np.zeros(spec.act_dim, np.float32))
        render = (time.perf_counter() - t0) / 3
    finally:
        env.close()
    batch = {k: np.repeat(v[None], 16, 0) for k, v in obs.items() if k != "state"}
    encode = _warm_seconds(lambda: features.extract(batch), repeats=2, min_s=0.0) / 16
    return load_s, render + encode, sum(v.nbytes for k, v in obs.items() if k.startswith("pixels")), gen_s


def _draw_a_learning_curve() -> None:
    """What a trial does last (``metrics.plot_learning_curve`` on a few rows), in a scratch folder."""
    import csv
    import tempfile
    from pathlib import Path

    from ..metrics import COLUMNS, plot_learning_curve

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "metrics.csv"
        with path.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=COLUMNS)
            w.writeheader()
            for i in range(3):
                w.writerow({"iteration": i, "env_steps": 1000 * i, "eval_return": float(i), "eval_success": 0.5})
        plot_learning_curve(path, Path(tmp) / "curve.png", "probe")


def resting_mb() -> float:
    """This process tree's resident size once its garbage is collected and the heap's freed blocks
    are returned (``allocator.release_freed_memory``): what a trial started now starts from."""
    import gc

    from ..allocator import release_freed_memory

    gc.collect()
    release_freed_memory()
    return rss_tree_mb()


def rss_tree_mb() -> float:
    """Resident memory now of this process and all its children (env workers), in MB."""
    try:
        import psutil
    except ImportError:  # this process alone
        return _rss_mb()
    me = psutil.Process()
    total = 0
    for proc in [me, *me.children(recursive=True)]:
        try:
            total += proc.memory_info().rss
        except (psutil.NoSuchProcess, psutil.AccessDenied):  # a worker that just ended
            continue
    return total / 2**20


class PeakMemory:
    """The peak resident memory (MB) of this process and its children while a block runs, sampled
    every ``every`` seconds by a thread and once more on exit: a trial's own peak, where the
    process's high-water mark (``ru_maxrss``) would carry an earlier trial's of a sequential sweep.
    What the sweep records as a trial's ``peak_mem_mb``, beside the predicted one."""

    def __init__(self, every: float = 0.5) -> None:
        import threading

        self.every, self.peak_mb = every, 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="peak-memory", daemon=True)

    def _watch(self) -> None:
        while not self._stop.wait(self.every):
            self.sample()

    def sample(self) -> float:
        """Take one sample now; returns the peak so far."""
        self.peak_mb = max(self.peak_mb, rss_tree_mb())
        return self.peak_mb

    def __enter__(self) -> PeakMemory:
        self.sample()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.sample()
        self._stop.set()
        self._thread.join()


@dataclass(frozen=True)
class Estimate:
    """A trial's predicted cost."""

    wall_s: float
    peak_mem_mb: float
    disk_mb: float
    phases: dict[str, float]
    """Seconds per phase: start, demos, bc, eval, rl, finish."""

    def to_json(self) -> dict[str, Any]:
        # 3 decimals: a tiny trial's prediction (a test's) must not round to 0
        return {k: round(v, 3) if isinstance(v, float) else v for k, v in dataclasses.asdict(self).items()} | {
            "phases": {k: round(v, 3) for k, v in self.phases.items()}
        }


def demo_length(cfg: TrainConfig) -> int:
    """Steps of each demo ``cfg``'s trial trains on, as the trainer will read them, capped by
    ``demo_steps``: the demo file's mean length where it is already on disk (human demos, a
    given file, expert demos generated earlier), else the length its construction gives (a
    DexMV task's ``demo_length``, an expert rollout's task horizon: 200 steps on door, whatever
    ``--horizon`` says, which only bounds the RL and evaluation episodes)."""
    from ..demos.dataset import demo_file_lengths
    from ..tasks import get_task

    spec = get_task(cfg.task)
    lengths = demo_file_lengths(spec, cfg.demo.demos, construction=cfg.demo.demo_construction, seed=cfg.seed,
                                count=cfg.demo.num_demos, **cfg.demo_env_kwargs())  # fmt: skip
    if lengths:
        n = float(np.mean(lengths[: cfg.demo.num_demos]))
    else:
        n = getattr(spec.sim, "demo_length", None) if cfg.demo.demo_construction == "release" else None
        n = n or spec.horizon
    return max(1, round(min(n, cfg.demo.demo_steps or n)))


def demo_file_key(cfg: TrainConfig) -> tuple:
    """Trials with the same key read the same demo file (generated once, by the first of them)."""
    release = cfg.demo.demo_construction == "release"
    return (cfg.task, str(cfg.demo.demos), cfg.demo.demo_construction, cfg.seed if release else None,
            cfg.demo.num_demos if release else None, str(cfg.demo_env_kwargs()))  # fmt: skip


def generated_steps(cfg: TrainConfig) -> int:
    """Env steps of generating ``cfg``'s expert demo file: the release's construction keeps its
    first ``num_demos`` rollouts of the task's demo length; the filtered file keeps the task's
    default number of successful ones (a floor: failed attempts are rolled out too)."""
    from ..tasks import get_task

    spec = get_task(cfg.task)
    if cfg.demo.demo_construction == "release":
        return cfg.demo.num_demos * int(getattr(spec.sim, "demo_length", None) or spec.horizon)
    return spec.defaults.num_demos * spec.horizon


def estimate(cfg: TrainConfig, p: Probe, *, demos_cached: bool = False, demos_generated: bool = False,
             launch_mb: float | None = None) -> Estimate:  # fmt: skip
    """``cfg``'s (resolved) cost from its layout's probe and its budget; ``demos_cached``: an
    earlier trial (or run) has its demo features in the cache, so none are rendered;
    ``demos_generated``: an earlier trial of the sweep generates its demo file (the probe found it
    missing), so this one reads it; ``launch_mb``: the resident size of the process the trial will
    run in, at its start (``resting_mb``), where that is this process."""
    from ..tasks import get_task
    from ..trainer import RELEASE_BC_EVAL, bc_evaluations

    spec = get_task(cfg.task)
    horizon = cfg.env.horizon or spec.horizon
    demo_samples = cfg.demo.num_demos * demo_length(cfg)
    dapg = cfg.learner == "dapg"
    iterations = cfg.algo.iterations if dapg else 0
    evals = len(bc_evaluations(cfg)) + iterations  # as the trainer decides them
    rl_samples = cfg.algo.trajectories * horizon
    one_eval = cfg.eval.eval_episodes * horizon * p.step_s
    # under the release's EMA timing a DAPG trial's evaluation after BC is the release's own
    # (``Trainer.evaluate_after_bc``): RELEASE_BC_EVAL episodes in the main process
    # (``Sampler.sample_main_process``: each episode a round of a group's worlds, the others padding)
    per_group = max(1, cfg.execution.workers // max(cfg.execution.env_groups, 1))
    release_bc = dapg and release_ema(cfg) and cfg.ema.ema_streams
    after_bc = RELEASE_BC_EVAL * horizon * per_group * p.step_s if release_bc else one_eval
    # after each DAPG iteration the evaluation runs beside the value fit where the workers run it
    hidden = min(one_eval, rl_samples * p.vf_s_per_sample) if p.eval_overlaps and dapg else 0.0
    phases = {
        "start": p.start_s,
        # pixel demos' features are cached across trials; state demos are replayed by each trial
        "demos": p.demo_load_s + (0.0 if demos_cached and cfg.obs != "state" else demo_samples * p.demo_frame_s)
        + (0.0 if demos_generated else generated_steps(cfg) * p.demo_gen_s_per_step),
        "bc": cfg.algo.bc_epochs * demo_samples * p.bc_s_per_sample,
        "eval": after_bc + (evals - 1) * one_eval - iterations * hidden,
        "rl": iterations * (rl_samples * p.step_s + rl_samples * p.update_s_per_sample),
        "finish": p.finish_s,
    }
    # the probe's peak; in a process that holds more than the probe left behind (a sweep's, after
    # its other probes), that plus what the trial adds (door's state trials held 1.2 GB after the
    # sweep's rrl probes where their own probe, the first, had peaked at 0.98 GB)
    resident = p.rss_mb if launch_mb is None else max(p.rss_mb, launch_mb + p.rss_mb - p.rest_mb)
    feat_mb = demo_samples * p.feature_dim * 4 / 2**20
    rendered = not (demos_cached and cfg.obs != "state")  # a cached trial renders no demo frame
    frames_mb = demo_samples * p.frame_bytes / 2**20 if rendered else 0.0  # rendered demos are held until encoded
    buffers_mb = 3 * rl_samples * (p.feature_dim + spec.act_dim) * 4 / 2**20 if dapg else 0.0
    sizes = [p.feature_dim, *cfg.algo.policy_hidden, spec.act_dim]
    policy = sum(a * b + b for a, b in itertools.pairwise(sizes))
    vf = [p.feature_dim + 4, *cfg.algo.vf_hidden, 1]
    baseline = sum(a * b + b for a, b in itertools.pairwise(vf))
    ckpt_mb = (policy + 3 * baseline) * 4 / 2**20  # the policy; the baseline with Adam's two moments
    cache_mb = feat_mb if cfg.obs != "state" and not demos_cached else 0.0  # a new demo-feature cache entry
    return Estimate(
        wall_s=sum(phases.values()),
        peak_mem_mb=resident + frames_mb + feat_mb + buffers_mb,
        disk_mb=ckpt_mb + cache_mb + LOG_MB,
        phases=phases,
    )


def floor_probe(cfg: TrainConfig) -> Probe:
    """A probe that measures nothing: zero seconds and zero resident memory, the smallest feature
    width the trial can have (the state vector, or the registry's encoder width plus proprio) and
    its exact frame size. ``estimate`` from it is a floor of the trial's memory and disk, known from
    the config alone, before anything that scales with the budget runs."""
    from ..tasks import get_task

    spec = get_task(cfg.task)
    dim = spec.state_dim
    name = obs_encoder(cfg.obs)
    if name:
        dim = spec.proprio_width(cfg.encoder.proprio)
        try:
            from hindex_repr.registry import get_entry

            dim += get_entry(name).cfg.feature_dim
        except Exception:  # timm or a factory: its width is known only once built
            pass
    frame = cfg.env.size * cfg.env.size * 3 * len(cfg.env.cameras or spec.cameras) if name else 0
    return Probe(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dim, frame, 0.0)


def check_floor(trials: list, out: Any, parallel: int = 1) -> None:
    """Refuse (``ConfigError``, one line) trials whose memory or disk floor (``floor_probe``)
    already cannot fit this machine: called before any probe, so a budget that cannot fit is refused
    in milliseconds instead of exhausting memory while it is measured."""
    from hindex_repr.errors import ConfigError

    floors = {t.name: estimate(t.config.resolved(), floor_probe(t.config.resolved())) for t in trials}
    refuse, _ = check_budget(floors, out, parallel)
    if refuse:
        raise ConfigError("; ".join(refuse) + " (its floor, from the settings alone; nothing ran)")


def estimate_trials(
    trials: list, *, on_probe=None, out: Any = None, parallel: int = 1, in_process: bool | None = None
) -> dict[str, Estimate]:
    """Each trial's estimate (``Trial`` objects from ``enumerate_trials``), one probe per layout.
    ``out`` (the sweep folder): first refuse trials whose floor cannot fit (``check_floor``).
    ``in_process``: the trials run in this process, one after another (the local backend without
    ``--parallel``; default ``parallel == 1``): each is priced from what this process holds."""
    if out is not None:
        check_floor(trials, out, parallel)
    probes: dict[tuple, Probe] = {}
    cached: set[tuple] = set()
    generated: set[tuple] = set()  # demo files the sweep's first trial of each generates
    out: dict[str, Estimate] = {}
    configs = {t.name: t.config.resolved() for t in trials}
    for t in trials:
        key = layout_key(configs[t.name])
        if key not in probes:
            probes[key] = probe(configs[t.name])
            if on_probe is not None:
                on_probe(t, probes[key])
    # trials one at a time run in this process, which starts each from what it holds after the probes
    launch = resting_mb() if (parallel == 1 if in_process is None else in_process) else None
    for t in trials:
        cfg = configs[t.name]
        demos = demo_cache_key(cfg)
        # cached by an earlier trial of this sweep, or on disk already (an earlier sweep, a resumed one)
        # each trial's own demo file (the release's construction has one per seed): on disk already, or
        # generated by an earlier trial of this sweep, it is read, not generated
        read = _demo_file_on_disk(cfg) or demo_file_key(cfg) in generated
        out[t.name] = estimate(cfg, probes[layout_key(cfg)], demos_cached=demos in cached or demo_features_cached(cfg),
                               demos_generated=read, launch_mb=launch)  # fmt: skip
        cached.add(demos)
        generated.add(demo_file_key(cfg))
    return out


def format_table(trials: list, estimates: dict[str, Estimate], parallel: int = 1) -> list[str]:
    """The dry run's table: one line per trial and the total (wall over ``parallel`` at once)."""
    lines = [f"{'trial':<34} {'wall':>9} {'peak mem':>10} {'disk':>9}"]
    for t in trials:
        e = estimates[t.name]
        lines.append(f"{t.name:<34} {_dur(e.wall_s):>9} {_mb(e.peak_mem_mb):>10} {_mb(e.disk_mb, 1):>9}")
    total = sum(e.wall_s for e in estimates.values())
    mem = max((e.peak_mem_mb for e in estimates.values()), default=0.0) * min(parallel, len(estimates) or 1)
    disk = sum(e.disk_mb for e in estimates.values())
    lines.append(f"{'total' + (f' ({parallel} at once)' if parallel > 1 else ''):<34} "
                 f"{_dur(total / max(parallel, 1)):>9} {_mb(mem):>10} {_mb(disk, 1):>9}")  # fmt: skip
    return lines


def _dur(s: float) -> str:
    from ..progress import human_duration

    return human_duration(s)


LONG_WALL_S = 7 * 86400
"""A sweep predicted to take longer than this (at its parallelism) is named in a warning."""


def _mb(mb: float, digits: int = 0) -> str:
    """A size in MB as a person reads it: ``850 MB``, ``3.8 GB``, ``1.49 TB``."""
    if mb >= 2**20:
        return f"{mb / 2**20:,.2f} TB"
    return f"{mb / 2**10:,.1f} GB" if mb >= 2**10 else f"{mb:,.{digits}f} MB"


def check_budget(estimates: dict[str, Estimate], out, parallel: int = 1) -> tuple[list[str], list[str]]:
    """(refusals, warnings) for a sweep's predictions before launch: disk beyond what is free
    under ``out`` and a trial's (or ``parallel`` trials') memory beyond this machine's are
    refused (they cannot finish); a wall time beyond ``LONG_WALL_S`` is the warning, which a sweep
    refuses too unless ``--force`` (``hindex_rl.bench.sweep.enforce_budget``)."""
    import shutil
    from pathlib import Path

    refuse, warn = [], []
    if not estimates:
        return refuse, warn
    fix = "lower --horizon, --iterations, --trajectories or --num-demos"
    disk = sum(e.disk_mb for e in estimates.values())
    probe = Path(out)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free / 2**20
    if disk > free:
        refuse.append(f"the sweep is predicted to write {_mb(disk)} but {_mb(free)} is free under {probe}; {fix}, "
                      "or choose another --out")  # fmt: skip
    try:
        import psutil

        ram = psutil.virtual_memory().total / 2**20
    except ImportError:
        import os

        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    name, worst = max(((n, e.peak_mem_mb) for n, e in estimates.items()), key=lambda kv: kv[1])
    at_once = worst * min(parallel, len(estimates))
    if at_once > ram:
        who = f"{name}" + (f" x {min(parallel, len(estimates))} at once" if parallel > 1 else "")
        refuse.append(f"{who} is predicted to need {_mb(at_once)} of memory, this machine has {_mb(ram)}; {fix}"
                      + (", or lower --parallel" if parallel > 1 else ""))  # fmt: skip
    wall = sum(e.wall_s for e in estimates.values()) / max(parallel, 1)
    if wall > LONG_WALL_S or not math.isfinite(wall):
        name, longest = max(((n, e.wall_s) for n, e in estimates.items()), key=lambda kv: kv[1])
        warn.append(f"the sweep is predicted to take {_dur(wall)} (longest trial {name}: {_dur(longest)}); check "
                    f"the budget ({fix}) or spread it over more machines (--backend ray)")  # fmt: skip
    return refuse, warn
