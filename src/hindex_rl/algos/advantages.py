"""Discounted returns and generalised advantage estimates, path by path."""

from __future__ import annotations

import numpy as np


def discount_cumsum(x: np.ndarray, gamma: float) -> np.ndarray:
    """y[t] = sum_k gamma^k x[t+k]."""
    out = np.zeros(len(x), dtype=np.float64)
    acc = 0.0
    for t in range(len(x) - 1, -1, -1):
        acc = x[t] + gamma * acc
        out[t] = acc
    return out


def gae(rewards: np.ndarray, values: np.ndarray, gamma: float, lam: float, terminated: bool) -> np.ndarray:
    """GAE(gamma, lambda) advantages; a truncated path bootstraps with its last value (mjrl)."""
    bootstrap = 0.0 if terminated else values[-1]
    v_next = np.append(values[1:], bootstrap)
    deltas = rewards + gamma * v_next - values
    return discount_cumsum(deltas, gamma * lam)
