"""Trajectory sampling across N environment workers with batched feature extraction.

Each step, the observations of all workers are turned into policy inputs in one batch
(one encoder call), the policy acts for all of them at once, and the vector env steps.
Episode seeds are given explicitly, so a resumed run reproduces an uninterrupted one.

Exploration noise is drawn per episode: each episode gets its own generator, seeded from the
run's noise generator in episode order. So what an episode samples depends on its seed and its
place in the list, not on how episodes are spread over workers, rounds or pipeline groups:
the same group size gives bit-identical trajectories, another batch size differs only by float
rounding (``tests/test_rl_training.py``).

``groups=G`` pipelines the workers in G groups: while group A's frames are encoded and its
actions chosen, the other groups' workers step and render (``step_async``/``step_wait``). It
pays where env workers and the encoder do not compete for the same cores (more cores than
workers plus encoder threads, GPU rendering); on a 2-core CPU it is slower
(``benchmarks/results/rl_throughput.md``, the pipelined rows). Each group's frames are one
encoder batch, so with EMA-BN (momentum > 0) the statistics see batches of ``workers / G`` frames: the same
trajectories as unpipelined only for frozen features.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Generator
from dataclasses import dataclass, field

import numpy as np
import torch

from hindex_repr.errors import ConfigError

from .algos.policy import GaussianMLPPolicy
from .features import CombinedFeatures, FrameHistory
from .tasks.spec import TaskSpec, get_task


@dataclass
class Trajectory:
    """One episode as the learner sees it (policy inputs, not raw frames)."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    goal_steps: int
    terminated: bool
    success: bool
    truncated: bool = False
    """Ended by the horizon (not by the task)."""
    alt_success: dict[str, bool] = field(default_factory=dict)
    """Episode success under each of the task's alternative rules (``TaskSpec.alt_goals``)."""

    def __len__(self) -> int:
        return len(self.rewards)


@dataclass
class SampleTimes:
    """Wall time split of sampling: stepping + rendering, feature extraction, policy."""

    env: float = 0.0
    features: float = 0.0
    policy: float = 0.0
    steps: int = 0
    extra: dict = field(default_factory=dict)

    def add(self, other: SampleTimes) -> None:
        self.env += other.env
        self.features += other.features
        self.policy += other.policy
        self.steps += other.steps


class Sampler:
    """Rolls out a policy on ``workers`` copies of a task, in ``groups`` pipelined groups, each
    group's features extracted in one batch (``groups=1``: one batch for all, per step)."""

    def __init__(
        self,
        task: str | TaskSpec,
        features: CombinedFeatures,
        *,
        workers: int = 1,
        groups: int = 1,
        env_kwargs: dict | None = None,
        history: int = 1,
    ) -> None:
        from .envs import make_vector

        if groups < 1 or workers % groups:
            raise ConfigError(f"groups={groups} must be >= 1 and divide workers={workers} (equal groups)")
        self.spec = get_task(task)
        self.features, self.workers, self.groups = features, workers, groups
        self.history = FrameHistory.of(features, history)
        """How policy inputs are made from features (``frame_history`` frames, FLARE-fused)."""
        per = workers // groups
        self.envs = [
            make_vector(self.spec, per, features.obs_mode, asynchronous=workers > 1, **(env_kwargs or {}))
            for _ in range(groups)
        ]
        self.act_dim = self.spec.act_dim

    def env_config(self) -> dict:
        """The env's own description of what it renders and rewards (for config.json)."""
        return self.envs[0].call("config")[0]

    def close(self) -> None:
        for envs in self.envs:
            envs.close()

    def sample(
        self,
        policy: GaussianMLPPolicy,
        seeds: list[int],
        *,
        noise: torch.Generator | None,
    ) -> tuple[list[Trajectory], SampleTimes]:
        """One episode per seed; ``noise=None`` acts with the mean (evaluation). Episode i's
        noise comes from a generator seeded by the i-th draw from ``noise``."""
        n = self.workers
        gens: list[torch.Generator | None] = [None] * len(seeds)
        if noise is not None:
            draws = torch.randint(0, 2**62, (len(seeds),), generator=noise).tolist()
            gens = [torch.Generator().manual_seed(int(d)) for d in draws]
        trajs: list[Trajectory] = []
        times = SampleTimes()
        for r in range(0, len(seeds), n):
            real = seeds[r : r + n]
            # padding episodes (a last, short round) act with the mean and are dropped
            padded = real + [real[-1] + 7_919 * (j + 1) for j in range(n - len(real))]
            padded_gens = gens[r : r + n] + [None] * (n - len(real))
            trajs += self._round(policy, padded, padded_gens, times, len(real))[: len(real)]
        return trajs, times

    def _round(self, policy, seeds, gens, times: SampleTimes, n_real: int) -> list[Trajectory]:
        per = self.workers // self.groups
        runs = [  # a group holding only padding episodes sits the round out
            self._group(envs, policy, seeds[g * per : (g + 1) * per], gens[g * per : (g + 1) * per], times)
            for g, envs in enumerate(self.envs)
            if g * per < n_real
        ]
        results: list[list[Trajectory] | None] = [None] * len(runs)
        active = list(range(len(runs)))
        while active:  # round robin: each group encodes and acts, then its workers step meanwhile
            for g in list(active):
                try:
                    next(runs[g])
                except StopIteration as stop:
                    results[g] = stop.value
                    active.remove(g)
        return [t for group in results for t in group]  # type: ignore[union-attr]

    def _group(self, envs, policy, seeds, gens, times: SampleTimes) -> Generator[None, None, list[Trajectory]]:
        """One group's episodes; yields while its workers step (so other groups can encode)."""
        n = len(seeds)
        asynchronous = hasattr(envs, "step_async")
        t0 = time.perf_counter()
        if asynchronous:
            envs.reset_async(seed=seeds)
            yield
            t0 = time.perf_counter()
            obs, _ = envs.reset_wait()
        else:
            obs, _ = envs.reset(seed=seeds)
        times.env += time.perf_counter() - t0
        buf_o: list[list] = [[] for _ in range(n)]
        buf_a: list[list] = [[] for _ in range(n)]
        buf_r: list[list] = [[] for _ in range(n)]
        done = np.zeros(n, bool)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        goal_steps = np.zeros(n, int)
        alt_steps = {name: np.zeros(n, int) for name in self.spec.alt_goals}
        zero = torch.zeros(self.act_dim)
        noisy = any(g is not None for g in gens)
        hist, window = self.history, None
        while not done.all():
            t0 = time.perf_counter()
            feats_t = self.features(obs)
            feats = feats_t.numpy()
            if hist.k > 1:  # this group's windows: one per env, started at its episode's first frame
                window = hist.start(feats) if window is None else hist.push(window, feats)
                feats = hist.fuse(window, feats)
                feats_t = torch.from_numpy(feats)
            t1 = time.perf_counter()
            eps = None
            if noisy:
                eps = torch.stack([
                    torch.randn(self.act_dim, generator=g) if g is not None and not done[i] else zero
                    for i, g in enumerate(gens)
                ])  # fmt: skip
            act = policy.act(feats_t, eps).numpy().astype(np.float32)
            t2 = time.perf_counter()
            times.features += t1 - t0
            times.policy += t2 - t1
            if asynchronous:
                envs.step_async(act)
                yield  # the other groups encode while these workers step and render
                t2 = time.perf_counter()  # env time: what this group is waited on
                obs, rew, term, trunc, info = envs.step_wait()
            else:
                obs, rew, term, trunc, info = envs.step(act)
            times.env += time.perf_counter() - t2
            for i in np.flatnonzero(~done):
                buf_o[i].append(feats[i])
                buf_a[i].append(act[i])
                buf_r[i].append(rew[i])
                times.steps += 1
                if term[i] or trunc[i]:
                    done[i], terminated[i], truncated[i] = True, bool(term[i]), bool(trunc[i]) and not term[i]
                    goal_steps[i] = int(info["goal_steps"][i])
                    for name, counts in alt_steps.items():
                        counts[i] = int(info[f"goal_steps_{name}"][i])
        return [
            Trajectory(
                obs=np.asarray(buf_o[i], np.float32),
                actions=np.asarray(buf_a[i], np.float32),
                rewards=np.asarray(buf_r[i], np.float64),
                goal_steps=int(goal_steps[i]),
                terminated=bool(terminated[i]),
                truncated=bool(truncated[i]),
                success=self.spec.episode_success(int(goal_steps[i])),
                alt_success={name: self.spec.success(int(c[i])) for name, c in alt_steps.items()},
            )
            for i in range(n)
        ]


def ends_terminal(traj: Trajectory, time_limit: str) -> bool:
    """Whether GAE bootstraps ``traj``'s end with 0: a task termination always, a horizon end
    only with ``time_limit="terminal"`` (how mjrl stored gym 0.13's time-limit ``done``)."""
    if time_limit not in ("terminal", "bootstrap"):
        raise ValueError(f"time_limit must be 'terminal' or 'bootstrap', not {time_limit!r}")
    return traj.terminated or (time_limit == "terminal" and traj.truncated)


def evaluate_policy(
    sampler: Sampler, policy: GaussianMLPPolicy, seeds: list[int], *, pause: bool = True
) -> tuple[float, float, list[Trajectory]]:
    """(mean return, success rate, trajectories) of the mean action on episodes ``seeds``,
    with adaptive feature state (EMA-BN) paused unless ``pause=False`` (the release's timing):
    what training logs and ``Run.evaluate`` report."""
    if not seeds:
        return float("nan"), float("nan"), []
    with sampler.features.paused() if pause else contextlib.nullcontext():
        trajs, _ = sampler.sample(policy, seeds, noise=None)
    return float(np.mean([t.rewards.sum() for t in trajs])), float(np.mean([t.success for t in trajs])), trajs
