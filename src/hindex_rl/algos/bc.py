"""Behaviour cloning: MSE between the policy mean and demo actions (mjrl's BC)."""

from __future__ import annotations

import numpy as np
import torch

from .policy import GaussianMLPPolicy


def behaviour_clone(
    policy: GaussianMLPPolicy,
    obs: np.ndarray,
    act: np.ndarray,
    *,
    epochs: int = 5,
    batch_size: int = 32,
    lr: float = 1e-3,
    generator: torch.Generator | None = None,
) -> list[float]:
    """Train the policy mean on demo pairs; returns the mean loss of each epoch."""
    o, a = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(act, dtype=torch.float32)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(len(o), generator=generator)
        total = 0.0
        for i in range(0, len(o), batch_size):
            idx = perm[i : i + batch_size]
            loss = torch.nn.functional.mse_loss(policy(o[idx]), a[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / len(o))
    policy.clamp_log_std()
    return losses
