"""DAPG: NPG whose gradient also pulls towards demonstrations, with a decaying weight.

Per iteration k, RL advantages are whitened; each demo state-action gets the advantage
``lambda0 * lambda1^k``, both scaled by 1e-2 as in mjrl, and the likelihood-ratio gradient
over RL + demo samples (normalised by the number of RL samples) is NPG-stepped with the
Fisher of the RL samples only.
"""

from __future__ import annotations

import numpy as np
import torch

from .npg import NPGStats, flat_grad, npg_step
from .policy import GaussianMLPPolicy


def demo_weight(iteration: int, lam0: float, lam1: float) -> float:
    """The demo advantage at DAPG iteration ``iteration`` (0-based)."""
    return lam0 * lam1**iteration


def dapg_gradient(
    policy: GaussianMLPPolicy,
    obs: torch.Tensor,
    act: torch.Tensor,
    adv: np.ndarray,
    *,
    demo_obs: np.ndarray | None,
    demo_act: np.ndarray | None,
    iteration: int,
    lam0: float,
    lam1: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(flat DAPG gradient, whitened RL advantages) for one iteration (mjrl's train_from_paths)."""
    adv = (adv - adv.mean()) / (adv.std() + 1e-6)
    rl_adv = torch.as_tensor(adv, dtype=torch.float32)
    if demo_obs is not None and lam0 > 0:
        w = demo_weight(iteration, lam0, lam1)
        all_o = torch.cat([obs, torch.as_tensor(demo_obs, dtype=torch.float32)])
        all_a = torch.cat([act, torch.as_tensor(demo_act, dtype=torch.float32)])
        all_adv = 1e-2 * torch.cat([rl_adv / (rl_adv.std(unbiased=False) + 1e-8), torch.full((len(demo_obs),), w)])
    else:
        all_o, all_a, all_adv = obs, act, rl_adv
    # gradient of mean(LR * adv) at LR = 1, rescaled so it sums over RL samples' count
    ll = policy.log_likelihood(all_o, all_a)
    grad = flat_grad((ll * all_adv).mean(), list(policy.parameters())) * (len(all_o) / len(obs))
    return grad, rl_adv


def dapg_update(
    policy: GaussianMLPPolicy,
    obs: np.ndarray,
    act: np.ndarray,
    adv: np.ndarray,
    *,
    demo_obs: np.ndarray | None,
    demo_act: np.ndarray | None,
    iteration: int,
    lam0: float = 0.01,
    lam1: float = 0.95,
    delta: float = 0.05,
    cg_iters: int = 10,
    damping: float = 1e-4,
    cg_warm_start: bool = False,
) -> NPGStats:
    """One DAPG policy update from RL samples (and demos); returns the NPG statistics."""
    o, a = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(act, dtype=torch.float32)
    grad, rl_adv = dapg_gradient(
        policy, o, a, adv, demo_obs=demo_obs, demo_act=demo_act, iteration=iteration, lam0=lam0, lam1=lam1
    )
    return npg_step(
        policy, o, a, rl_adv, grad, delta=delta, cg_iters=cg_iters, damping=damping, cg_warm_start=cg_warm_start
    )
