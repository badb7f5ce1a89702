"""Conjugate gradient for A x = b with only matrix-vector products (mjrl's cg_solve)."""

from __future__ import annotations

from collections.abc import Callable

import torch


def conjugate_gradient(
    avp: Callable[[torch.Tensor], torch.Tensor],
    b: torch.Tensor,
    x0: torch.Tensor | None = None,
    iters: int = 10,
    tol: float = 1e-10,
) -> torch.Tensor:
    """Approximately solve ``A x = b`` for symmetric positive definite ``A``."""
    x = torch.zeros_like(b) if x0 is None else x0.clone()
    r = b - avp(x)
    p = r.clone()
    rr = r @ r
    for _ in range(iters):
        if rr < tol:
            break
        ap = avp(p)
        alpha = rr / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x
