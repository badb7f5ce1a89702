"""Episodes as the learner sees them, and the per-round bookkeeping both samplers share.

A round steps ``n`` episodes in lockstep. ``EpisodeBuffers`` collects each episode's policy
inputs, actions and rewards until it ends; ``draw_noise`` draws this step's exploration noise
from each episode's own generator (zero for finished or mean-action episodes). The pixel
sampler (``hindex_rl.sampler``) and the state rollout workers (``hindex_rl.state_rollouts``)
use both, so an episode is recorded the same way whichever path ran it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from .tasks.spec import TaskSpec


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
    """Time split of sampling: stepping + rendering, feature extraction, policy (seconds;
    with state rollout workers, summed over the worker processes)."""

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


def draw_noise(gens: list[torch.Generator | None], done: np.ndarray, act_dim: int) -> torch.Tensor | None:
    """This step's standard-normal noise, one row per episode: drawn from the episode's own
    generator while it runs, zero once it ended or when it acts with the mean (``None``);
    ``None`` when no episode of the round explores."""
    if all(g is None for g in gens):
        return None
    zero = torch.zeros(act_dim)
    return torch.stack([
        torch.randn(act_dim, generator=g) if g is not None and not done[i] else zero
        for i, g in enumerate(gens)
    ])  # fmt: skip


class EpisodeBuffers:
    """The running episodes of one round: what each recorded, and whether and how it ended."""

    def __init__(self, spec: TaskSpec, n: int) -> None:
        self.spec = spec
        self.obs: list[list] = [[] for _ in range(n)]
        self.act: list[list] = [[] for _ in range(n)]
        self.rew: list[list] = [[] for _ in range(n)]
        self.done = np.zeros(n, bool)
        self.terminated = np.zeros(n, bool)
        self.truncated = np.zeros(n, bool)
        self.goal_steps = np.zeros(n, int)
        self.alt_steps = {name: np.zeros(n, int) for name in spec.alt_goals}

    def running(self) -> np.ndarray:
        """Indices of the episodes that have not ended."""
        return np.flatnonzero(~self.done)

    def record(self, i: int, obs, act, rew, term: bool, trunc: bool, info: dict, j: int | None = None) -> None:
        """Episode ``i``'s step: its policy input, action and reward, and, if the step ended it,
        the goal counts from ``info`` (``info[key][j]`` for a vector env's batched info)."""
        self.obs[i].append(obs)
        self.act[i].append(act)
        self.rew[i].append(rew)
        if term or trunc:
            self.done[i], self.terminated[i], self.truncated[i] = True, bool(term), bool(trunc) and not term
            pick = (lambda k: info[k]) if j is None else (lambda k: info[k][j])
            self.goal_steps[i] = int(pick("goal_steps"))
            for name, counts in self.alt_steps.items():
                counts[i] = int(pick(f"goal_steps_{name}"))

    def trajectories(self) -> list[Trajectory]:
        spec = self.spec
        return [
            Trajectory(
                obs=np.asarray(self.obs[i], np.float32),
                actions=np.asarray(self.act[i], np.float32),
                rewards=np.asarray(self.rew[i], np.float64),
                goal_steps=int(self.goal_steps[i]),
                terminated=bool(self.terminated[i]),
                truncated=bool(self.truncated[i]),
                success=spec.episode_success(int(self.goal_steps[i])),
                alt_success={name: spec.success(int(c[i])) for name, c in self.alt_steps.items()},
            )
            for i in range(len(self.done))
        ]
