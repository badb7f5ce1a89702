"""Trajectory sampling across N environment workers with batched feature extraction.

Each step, the observations of all workers are turned into policy inputs in one batch
(one encoder call), the policy acts for all of them at once, and the vector env steps.
Episode seeds are given explicitly, so a resumed run reproduces an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from .algos.policy import GaussianMLPPolicy
from .features import CombinedFeatures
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
    """Rolls out a policy on ``workers`` copies of a task, features extracted in one batch."""

    def __init__(
        self,
        task: str | TaskSpec,
        features: CombinedFeatures,
        *,
        workers: int = 1,
        env_kwargs: dict | None = None,
    ) -> None:
        from .envs import make_vector

        self.spec = get_task(task)
        self.features, self.workers = features, workers
        self.envs = make_vector(self.spec, workers, features.obs_mode, asynchronous=workers > 1, **(env_kwargs or {}))
        self.act_dim = self.spec.act_dim

    def env_config(self) -> dict:
        """The env's own description of what it renders and rewards (for config.json)."""
        return self.envs.call("config")[0]

    def close(self) -> None:
        self.envs.close()

    def sample(
        self,
        policy: GaussianMLPPolicy,
        seeds: list[int],
        *,
        noise: torch.Generator | None,
    ) -> tuple[list[Trajectory], SampleTimes]:
        """One episode per seed; ``noise=None`` acts with the mean (evaluation)."""
        n = self.workers
        trajs: list[Trajectory] = []
        times = SampleTimes()
        for r in range(0, len(seeds), n):
            batch_seeds = seeds[r : r + n]
            padded = batch_seeds + [batch_seeds[-1] + 7_919 * (j + 1) for j in range(n - len(batch_seeds))]
            trajs += self._round(policy, padded, noise, times)[: len(batch_seeds)]
        return trajs, times

    def _round(self, policy, seeds, noise, times: SampleTimes) -> list[Trajectory]:
        n = self.workers
        t0 = time.perf_counter()
        obs, _ = self.envs.reset(seed=seeds)
        times.env += time.perf_counter() - t0
        buf_o: list[list] = [[] for _ in range(n)]
        buf_a: list[list] = [[] for _ in range(n)]
        buf_r: list[list] = [[] for _ in range(n)]
        done = np.zeros(n, bool)
        terminated = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        goal_steps = np.zeros(n, int)
        alt_steps = {name: np.zeros(n, int) for name in self.spec.alt_goals}
        while not done.all():
            t0 = time.perf_counter()
            feats_t = self.features(obs)
            feats = feats_t.numpy()
            t1 = time.perf_counter()
            eps = None if noise is None else torch.randn((n, self.act_dim), generator=noise)
            act = policy.act(feats_t, eps).numpy()
            t2 = time.perf_counter()
            obs, rew, term, trunc, info = self.envs.step(act.astype(np.float32))
            t3 = time.perf_counter()
            times.features += t1 - t0
            times.policy += t2 - t1
            times.env += t3 - t2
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
