"""Natural policy gradient: the vanilla gradient preconditioned by the Fisher (KL Hessian).

``step = alpha * F^-1 g`` with ``alpha = sqrt(delta / (g^T F^-1 g))``, so the quadratic
approximation of the KL between old and new policy equals delta / 2 (mjrl's normalised step).
F is the Hessian of the mean KL on RL samples, solved with 10 CG iterations and damping.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .cg import conjugate_gradient
from .policy import GaussianMLPPolicy, mean_kl


@dataclass(frozen=True)
class NPGStats:
    alpha: float
    """Step length along F^-1 g."""
    g_Finv_g: float
    kl: float
    """Mean KL(old || new) on the RL samples after the step."""
    surrogate_before: float
    surrogate_after: float


def surrogate(
    policy: GaussianMLPPolicy, obs: torch.Tensor, act: torch.Tensor, adv: torch.Tensor, old_ll: torch.Tensor
) -> torch.Tensor:
    """CPI surrogate mean(exp(logp_new - logp_old) * adv)."""
    return (torch.exp(policy.log_likelihood(obs, act) - old_ll) * adv).mean()


def flat_grad(y: torch.Tensor, params: list[torch.nn.Parameter], **kw) -> torch.Tensor:
    return torch.cat([g.reshape(-1) for g in torch.autograd.grad(y, params, **kw)])


def fisher_vector_product(policy: GaussianMLPPolicy, obs: torch.Tensor, damping: float):
    """v -> (H_KL + damping I) v at the current parameters (the old policy)."""
    params = list(policy.parameters())
    with torch.no_grad():
        old_mean, old_log_std = policy(obs), policy.log_std.clone()

    def fvp(v: torch.Tensor) -> torch.Tensor:
        kl = mean_kl(policy, obs, old_mean, old_log_std)
        g = flat_grad(kl, params, create_graph=True)
        return flat_grad(g @ v, params) + damping * v

    return fvp


def npg_step(
    policy: GaussianMLPPolicy,
    rl_obs: torch.Tensor,
    rl_act: torch.Tensor,
    rl_adv: torch.Tensor,
    grad: torch.Tensor,
    *,
    delta: float,
    cg_iters: int = 10,
    damping: float = 1e-4,
    cg_warm_start: bool = False,
) -> NPGStats:
    """Apply one normalised natural-gradient step along ``grad`` (already computed).

    CG starts at 0, as mjrl's ``cg_solve`` does (it ignores its ``x_0``): then the quadratic
    model of the step's KL is exactly delta / 2. ``cg_warm_start`` starts at ``grad`` instead.
    """
    with torch.no_grad():
        old_ll = policy.log_likelihood(rl_obs, rl_act)
        old_mean, old_log_std = policy(rl_obs), policy.log_std.clone()
        before = float(surrogate(policy, rl_obs, rl_act, rl_adv, old_ll))
    fvp = fisher_vector_product(policy, rl_obs, damping)
    step_dir = conjugate_gradient(fvp, grad, x0=grad.clone() if cg_warm_start else None, iters=cg_iters)
    gFg = float(grad @ step_dir)
    alpha = (abs(delta / (gFg + 1e-20))) ** 0.5
    policy.set_flat_params(policy.flat_params() + alpha * step_dir)
    with torch.no_grad():
        after = float(surrogate(policy, rl_obs, rl_act, rl_adv, old_ll))
        kl = float(mean_kl(policy, rl_obs, old_mean, old_log_std))
    return NPGStats(alpha=alpha, g_Finv_g=gFg, kl=kl, surrogate_before=before, surrogate_after=after)
