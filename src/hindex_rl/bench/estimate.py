"""What a sweep will cost on this machine, before it runs: wall time, peak memory and disk per trial.

A short probe measures this machine for each distinct trial layout (the real sampler with the
trial's workers, rendering and encoder, a few steps; one demo frame rendered and encoded; one DAPG
update and one BC epoch on synthetic samples of the trial's sizes) in seconds, and the protocol's
budget turns the rates into a prediction:

    wall = start + demo frames x (render + encode) + BC epochs x demo samples x BC cost
           + evaluations x eval episodes x horizon x step + iterations x (trajectories x horizon
           x step + samples x update cost)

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

PROBE_STEPS = {"pixels": 8, "state": 40}
"""Steps per probe episode (pixels render every step; state steps are cheap)."""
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
    """Replaying, rendering and encoding one demo frame (0 for state runs)."""
    update_s_per_sample: float
    """DAPG update (gradient, CG, value fit) per RL sample."""
    bc_s_per_sample: float
    """One BC epoch's cost per demo sample."""
    rss_mb: float
    """Resident memory of the probe (this process and its largest worker)."""
    feature_dim: int
    frame_bytes: int
    """Bytes of one rendered observation (every camera) held before encoding (0 for state)."""
    probe_s: float
    """What the probe itself took."""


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


def probe(cfg: TrainConfig) -> Probe:
    """Measure ``cfg``'s layout (a resolved config) on this machine."""
    from ..agent import build_features
    from ..algos import GaussianMLPPolicy, ValueBaseline, behaviour_clone, dapg_update
    from ..sampler import Sampler
    from ..tasks import get_task

    t_all = time.perf_counter()
    spec = get_task(cfg.task)
    pixels = cfg.obs != "state"
    name = obs_encoder(cfg.obs)
    if name and parse_encoder_name(name).kind != "factory":
        # rates do not depend on the weights' values: probe with random ones, so a dry run needs no
        # download (a user's factory is built as it will run)
        cfg = dataclasses.replace(cfg, weights="random")
    kw = cfg.env_kwargs() | {"max_episode_steps": PROBE_STEPS["pixels" if pixels else "state"]}
    t0 = time.perf_counter()
    features = build_features(cfg, spec)
    sampler = Sampler(spec, features, workers=cfg.workers, groups=cfg.env_groups, env_kwargs=kw,
                      history=cfg.frame_history)  # fmt: skip
    in_dim = sampler.history.out_dim
    policy = GaussianMLPPolicy(in_dim, spec.act_dim, cfg.policy_hidden)
    episodes = list(range(cfg.workers if pixels else max(cfg.trajectories, cfg.workers)))
    try:
        sampler.sample(policy, episodes[: cfg.workers], noise=None)  # warm-up: compile, caches
        start = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, times = sampler.sample(policy, episodes, noise=torch.Generator().manual_seed(0))
        step_s = (time.perf_counter() - t0) / max(times.steps, 1)
    finally:
        sampler.close()
    demo_frame_s, frame_bytes = 0.0, 0
    if pixels:
        from ..envs import make

        env = make(spec, "pixels", **{**cfg.env_kwargs(), **spec.scene_kwargs(cfg.scene("demos"))})
        try:
            obs, _ = env.reset(seed=0)
            t0 = time.perf_counter()
            for _ in range(3):
                obs, *_ = env.step(np.zeros(spec.act_dim, np.float32))
            render = (time.perf_counter() - t0) / 3
        finally:
            env.close()
        frame_bytes = sum(v.nbytes for k, v in obs.items() if k.startswith("pixels"))
        batch = {k: np.repeat(v[None], 16, 0) for k, v in obs.items() if k != "state"}
        features.extract(batch)
        t0 = time.perf_counter()
        features.extract(batch)
        demo_frame_s = render + (time.perf_counter() - t0) / 16
    n = 2000
    rng = np.random.default_rng(0)
    x = rng.standard_normal((n, in_dim)).astype(np.float32)
    a = rng.standard_normal((n, spec.act_dim)).astype(np.float32)
    t0 = time.perf_counter()
    dapg_update(policy, x, a, rng.standard_normal(n), demo_obs=x[:200], demo_act=a[:200], iteration=0)
    ValueBaseline(in_dim, cfg.vf_hidden, epochs=cfg.vf_epochs).fit([x], [rng.standard_normal(n)])
    update = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    behaviour_clone(policy, x, a, epochs=1, batch_size=cfg.bc_batch_size)
    bc = (time.perf_counter() - t0) / n
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # KiB on Linux
    return Probe(start, step_s, demo_frame_s, update, bc, _rss_mb() + children * cfg.workers,
                 features.features_dim, frame_bytes, time.perf_counter() - t_all)  # fmt: skip


@dataclass(frozen=True)
class Estimate:
    """A trial's predicted cost."""

    wall_s: float
    peak_mem_mb: float
    disk_mb: float
    phases: dict[str, float]
    """Seconds per phase: start, demos, bc, eval, rl."""

    def to_json(self) -> dict[str, Any]:
        # 3 decimals: a tiny trial's prediction (a test's) must not round to 0
        return {k: round(v, 3) if isinstance(v, float) else v for k, v in dataclasses.asdict(self).items()} | {
            "phases": {k: round(v, 3) for k, v in self.phases.items()}
        }


def demo_cache_key(cfg: TrainConfig) -> tuple:
    """What a pixel trial's demo-feature cache entry depends on (``features.cached_features``):
    trials sharing it render and encode the demos once, the later ones read the cache."""
    d = cfg.to_json()
    keys = ("task", "obs", "weights", "adapter", "demos", "num_demos", "demo_steps", "cameras", "size",
            "render_quality", "demo_construction", "dexmv_scenes", "precision", "bf16", "encoder_backend", "momentum",
            "ema_scope")  # fmt: skip
    seed = cfg.seed if cfg.demo_construction == "release" else None
    return (*(str(d.get(k)) for k in keys), seed)


def estimate(cfg: TrainConfig, p: Probe, *, demos_cached: bool = False) -> Estimate:
    """``cfg``'s (resolved) cost from its layout's probe and its budget; ``demos_cached``: an
    earlier trial (or run) has its demo features in the cache, so none are rendered."""
    from ..tasks import get_task

    spec = get_task(cfg.task)
    horizon = cfg.horizon or spec.horizon
    demo_len = getattr(spec.sim, "demo_length", None) or horizon
    demo_len = min(demo_len, cfg.demo_steps or demo_len)
    demo_samples = cfg.num_demos * demo_len
    dapg = cfg.learner == "dapg"
    iterations = cfg.iterations if dapg else 0
    evals = 1 + iterations if dapg else 1 + (cfg.bc_epochs // cfg.bc_eval_every if cfg.bc_eval_every else 0)
    rl_samples = cfg.trajectories * horizon
    phases = {
        "start": p.start_s,
        "demos": 0.0 if demos_cached else demo_samples * p.demo_frame_s,
        "bc": cfg.bc_epochs * demo_samples * p.bc_s_per_sample,
        "eval": evals * cfg.eval_episodes * horizon * p.step_s,
        "rl": iterations * (rl_samples * p.step_s + rl_samples * p.update_s_per_sample),
    }
    feat_mb = demo_samples * p.feature_dim * 4 / 2**20
    frames_mb = demo_samples * p.frame_bytes / 2**20  # rendered demos are held until encoded
    buffers_mb = 3 * rl_samples * (p.feature_dim + spec.act_dim) * 4 / 2**20 if dapg else 0.0
    sizes = [p.feature_dim, *cfg.policy_hidden, spec.act_dim]
    policy = sum(a * b + b for a, b in itertools.pairwise(sizes))
    vf = [p.feature_dim + 4, *cfg.vf_hidden, 1]
    baseline = sum(a * b + b for a, b in itertools.pairwise(vf))
    ckpt_mb = (policy + 3 * baseline) * 4 / 2**20  # the policy; the baseline with Adam's two moments
    cache_mb = feat_mb if cfg.obs != "state" and not demos_cached else 0.0  # a new demo-feature cache entry
    return Estimate(
        wall_s=sum(phases.values()),
        peak_mem_mb=p.rss_mb + frames_mb + feat_mb + buffers_mb,
        disk_mb=ckpt_mb + cache_mb + LOG_MB,
        phases=phases,
    )


def estimate_trials(trials: list, *, on_probe=None) -> dict[str, Estimate]:
    """Each trial's estimate (``Trial`` objects from ``enumerate_trials``), one probe per layout."""
    probes: dict[tuple, Probe] = {}
    cached: set[tuple] = set()
    out: dict[str, Estimate] = {}
    for t in trials:
        cfg = t.config.resolved()
        key = layout_key(cfg)
        if key not in probes:
            probes[key] = probe(cfg)
            if on_probe is not None:
                on_probe(t, probes[key])
        demos = demo_cache_key(cfg)
        out[t.name] = estimate(cfg, probes[key], demos_cached=demos in cached)
        cached.add(demos)
    return out


def format_table(trials: list, estimates: dict[str, Estimate], parallel: int = 1) -> list[str]:
    """The dry run's table: one line per trial and the total (wall over ``parallel`` at once)."""
    lines = [f"{'trial':<34} {'wall':>9} {'peak mem':>10} {'disk':>9}"]
    for t in trials:
        e = estimates[t.name]
        lines.append(f"{t.name:<34} {_dur(e.wall_s):>9} {e.peak_mem_mb:>7.0f} MB {e.disk_mb:>6.1f} MB")
    total = sum(e.wall_s for e in estimates.values())
    mem = max((e.peak_mem_mb for e in estimates.values()), default=0.0) * min(parallel, len(estimates) or 1)
    disk = sum(e.disk_mb for e in estimates.values())
    lines.append(f"{'total' + (f' ({parallel} at once)' if parallel > 1 else ''):<34} "
                 f"{_dur(total / max(parallel, 1)):>9} {mem:>7.0f} MB {disk:>6.1f} MB")  # fmt: skip
    return lines


def _dur(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"
