"""Minibatch index draws shared by BC and the value fit: the library's epochs or mjrl's draws."""

from __future__ import annotations

import torch


def minibatch_indices(
    n: int, size: int, mode: str, *, mjrl_count: int, generator: torch.Generator | None = None
) -> list[torch.Tensor]:
    """Index batches: a shuffled pass (``epochs``) or ``mjrl_count`` with-replacement draws (``mjrl``)."""
    if mode == "epochs":
        perm = torch.randperm(n, generator=generator)
        return [perm[i : i + size] for i in range(0, n, size)]
    if mode == "mjrl":
        return [torch.randint(0, n, (size,), generator=generator) for _ in range(max(mjrl_count, 1))]
    raise ValueError(f"minibatches must be 'epochs' or 'mjrl', not {mode!r}")
