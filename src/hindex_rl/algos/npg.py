"""Natural policy gradient: the vanilla gradient preconditioned by the Fisher (KL Hessian).

``step = alpha * F^-1 g`` with ``alpha = sqrt(delta / (g^T F^-1 g))``, so the quadratic
approximation of the KL between old and new policy equals delta / 2 (mjrl's normalised step).
F is the Hessian of the mean KL on RL samples, solved with 10 CG iterations and damping.
"""

from __future__ import annotations

import warnings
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
    """v -> (H_KL + damping I) v at the current parameters (the old policy).

    H_KL is the Hessian of ``mean_kl`` at new = old, computed in closed form rather than by
    differentiating the KL twice: for a Gaussian whose mean mu(theta) and state-independent
    log-std s are separate, the mean block is ``J^T diag(2 / (2 sigma^2 + 1e-8)) J / N``
    (J = d mu / d theta; the residual term vanishes at new = old), the log-std block is
    diagonal (``4 sigma^2 (2 sigma^2 - 1e-8) / (2 sigma^2 + 1e-8)^2``, about 2) and the cross
    terms vanish. One forward-mode and one reverse-mode pass per product, against a forward pass
    and a graph built once: 2.2x faster than the double backward at door's sizes, equal to it to float
    rounding (``tests/test_rl_algos.py`` checks it against autograd's Hessian-vector product).
    The forward-mode pass is ``policy.mean_jvp``: the forward pass computed once per update, not
    once per product as ``torch.func.jvp`` did, with ``jvp``'s bits
    (``benchmarks/results/npg_update.md``).
    """
    from torch.func import functional_call, vjp

    params = dict(policy.named_parameters())
    names = [n for n in params if n != "log_std"]
    if next(iter(params)) != "log_std":
        raise TypeError(f"{type(policy).__name__}: expected log_std first in named_parameters()")
    mean_params = {n: params[n].detach() for n in names}
    sizes = [mean_params[n].numel() for n in names]
    k = policy.act_dim

    def mean(p: dict[str, torch.Tensor]) -> torch.Tensor:
        return functional_call(policy, p, (obs,))

    with warnings.catch_warnings():  # torch.func's own use of the deprecated torch.jit
        warnings.filterwarnings("ignore", category=FutureWarning, module=r"torch\.jit")
        _, mean_vjp = vjp(mean, mean_params)
    mean_jvp = policy.mean_jvp(obs)
    var = torch.exp(2 * policy.log_std.detach())
    weight = 2.0 / (2 * var + 1e-8) / len(obs)
    log_std_block = 4 * var * (2 * var - 1e-8) / (2 * var + 1e-8) ** 2

    def fvp(v: torch.Tensor) -> torch.Tensor:
        tangent = {n: t.view_as(mean_params[n]) for n, t in zip(names, torch.split(v[k:], sizes), strict=True)}
        (back,) = mean_vjp(mean_jvp(tangent) * weight)
        return torch.cat([log_std_block * v[:k], *[back[n].reshape(-1) for n in names]]) + damping * v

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
