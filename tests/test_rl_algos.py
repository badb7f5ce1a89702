"""The RL maths against hand computations: returns, GAE, CG, NPG step size, DAPG gradient, BC."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hindex_rl.algos import (
    GaussianMLPPolicy,
    behaviour_clone,
    conjugate_gradient,
    dapg_gradient,
    dapg_update,
    demo_weight,
    discount_cumsum,
    fisher_vector_product,
    gae,
    mean_kl,
    npg_step,
)
from hindex_rl.algos.npg import flat_grad


def test_discounted_returns_by_hand() -> None:
    np.testing.assert_allclose(
        discount_cumsum(np.array([1.0, 2.0, 3.0]), 0.9), [1 + 0.9 * 2 + 0.81 * 3, 2 + 0.9 * 3, 3]
    )


def test_gae_matches_the_double_sum() -> None:
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=7), rng.normal(size=7)
    g, lam = 0.99, 0.9
    for terminated in (True, False):
        v_next = np.append(v[1:], 0.0 if terminated else v[-1])
        delta = r + g * v_next - v
        expected = [sum((g * lam) ** l * delta[t + l] for l in range(7 - t)) for t in range(7)]  # noqa: E741
        np.testing.assert_allclose(gae(r, v, g, lam, terminated), expected, rtol=1e-12)


def test_cg_solves_a_known_spd_system() -> None:
    torch.manual_seed(0)
    m = torch.randn(20, 20, dtype=torch.float64)
    a = m @ m.T + 20 * torch.eye(20, dtype=torch.float64)
    b = torch.randn(20, dtype=torch.float64)
    x = conjugate_gradient(lambda v: a @ v, b, iters=30, tol=1e-30)
    np.testing.assert_allclose(x.numpy(), np.linalg.solve(a.numpy(), b.numpy()), rtol=1e-8, atol=1e-10)


def _toy(seed: int = 0, n: int = 256):
    torch.manual_seed(seed)
    pol = GaussianMLPPolicy(5, 3, (16, 16), init_log_std=-0.5)
    obs = torch.randn(n, 5)
    act = pol.act(obs, torch.randn(n, 3))
    adv = torch.randn(n)
    return pol, obs, act, adv


def test_fisher_vector_product_is_the_kl_hessian() -> None:
    pol, obs, _, _ = _toy(n=64)
    params = list(pol.parameters())
    with torch.no_grad():
        old_mean, old_ls = pol(obs), pol.log_std.clone()
    fvp = fisher_vector_product(pol, obs, damping=0.0)
    v = torch.randn(sum(p.numel() for p in params))
    # independent: finite differences of the KL gradient along v
    eps = 1e-3
    base = pol.flat_params()

    def kl_grad_at(theta):
        pol.set_flat_params(theta)
        return flat_grad(mean_kl(pol, obs, old_mean, old_ls), params)

    fd = (kl_grad_at(base + eps * v) - kl_grad_at(base - eps * v)) / (2 * eps)
    pol.set_flat_params(base)
    torch.testing.assert_close(fvp(v), fd, rtol=2e-2, atol=2e-4)
    assert float(v @ fvp(v)) > 0


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_fisher_vector_product_equals_the_double_backward(activation: str) -> None:
    """The closed form against autograd's Hessian-vector product of the mean KL (the
    definition, differentiated twice), with an uneven log-std."""
    torch.manual_seed(3)
    pol = GaussianMLPPolicy(7, 3, (16, 16), activation=activation, init_log_std=np.array([-1.0, 0.0, 0.7]))
    obs = torch.randn(200, 7)
    params = list(pol.parameters())
    with torch.no_grad():
        old_mean, old_ls = pol(obs), pol.log_std.clone()
    v = torch.randn(sum(p.numel() for p in params))
    g = flat_grad(mean_kl(pol, obs, old_mean, old_ls), params, create_graph=True)
    expected = flat_grad(g @ v, params) + 0.1 * v
    torch.testing.assert_close(fisher_vector_product(pol, obs, damping=0.1)(v), expected, rtol=1e-4, atol=1e-6)


def test_npg_step_meets_the_step_size_formula() -> None:
    # enough samples for a well-conditioned Fisher, a small delta for the quadratic regime
    pol, obs, act, adv = _toy(n=4000)
    grad = flat_grad((pol.log_likelihood(obs, act) * adv).mean(), list(pol.parameters()))
    before = pol.flat_params()
    delta = 1e-4
    stats = npg_step(pol, obs, act, adv, grad, delta=delta, cg_iters=200, damping=1e-4)
    step = pol.flat_params() - before
    assert stats.alpha == np.sqrt(delta / stats.g_Finv_g)
    # the quadratic model of the KL is delta / 2; the real KL must be close to it
    assert abs(stats.kl - delta / 2) < 0.05 * delta / 2
    assert float(step @ grad) > 0 and stats.surrogate_after > stats.surrogate_before


def test_dapg_gradient_equals_an_independent_loss() -> None:
    pol, obs, act, adv = _toy(seed=3)
    demo_o, demo_a = torch.randn(40, 5), torch.randn(40, 3)
    k, lam0, lam1 = 4, 0.01, 0.95
    # independent DAPG gradient (mjrl): whitened RL advantages, demo advantage lam0 * lam1^k
    a = adv.double()
    a = (a - a.mean()) / (a.std(unbiased=False) + 1e-6)
    w = torch.cat([a / (a.std(unbiased=False) + 1e-8), torch.full((40,), lam0 * lam1**k, dtype=torch.float64)])
    ll = pol.log_likelihood(torch.cat([obs, demo_o]), torch.cat([act, demo_a]))
    g_ref = flat_grad((ll * 1e-2 * w.float()).sum() / len(obs), list(pol.parameters()))
    demo = {"demo_obs": demo_o.numpy(), "demo_act": demo_a.numpy()}
    no_demo = {"demo_obs": None, "demo_act": None}

    def grad(policy, demos, lam0=lam0):
        return dapg_gradient(policy, obs, act, adv.numpy(), **demos, iteration=k, lam0=lam0, lam1=lam1)

    g, _ = grad(pol, demo)
    torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-7)
    # without demos the demo term vanishes; with lam0 = 0 too
    torch.testing.assert_close(grad(pol, no_demo)[0], grad(pol, demo, lam0=0.0)[0])
    assert demo_weight(k, lam0, lam1) == lam0 * lam1**k
    # the update is exactly one NPG step along that gradient
    twin = GaussianMLPPolicy(5, 3, (16, 16))
    twin.load_state_dict(pol.state_dict())
    _, rl_adv = grad(twin, demo)
    npg_step(twin, obs, act, rl_adv, g, delta=0.05)
    dapg_update(
        pol,
        obs.numpy(),
        act.numpy(),
        adv.numpy(),
        demo_obs=demo_o.numpy(),
        demo_act=demo_a.numpy(),
        iteration=k,
        lam0=lam0,
        lam1=lam1,
        delta=0.05,
    )
    torch.testing.assert_close(pol.flat_params(), twin.flat_params(), rtol=0, atol=0)


def test_policy_init_and_log_std_floor() -> None:
    pol = GaussianMLPPolicy(4, 2, (8, 8), init_log_std=np.array([-5.0, 0.1]), min_log_std=-3.0)
    assert pol.log_std.tolist() == [-3.0, np.float32(0.1)]
    obs, act = (
        np.random.default_rng(0).normal(2, 3, (100, 4)),
        np.random.default_rng(1).normal(1, 2, (100, 2)),
    )
    pol.set_transforms(obs, act)
    with torch.no_grad():
        mean = pol(torch.tensor(obs, dtype=torch.float32))
    # tiny last layer: the initial mean sits near the demo action mean
    np.testing.assert_allclose(mean.mean(0).numpy(), act.mean(0), atol=0.1)


def test_bc_loss_decreases_on_demo_data(shared_data) -> None:
    from hindex_rl import demos

    ds = demos.load("door", "human")
    obs = np.concatenate([d.observations for d in ds.demos[:5]]).astype(np.float32)
    act = np.concatenate([d.actions for d in ds.demos[:5]]).astype(np.float32)
    torch.manual_seed(0)
    pol = GaussianMLPPolicy(39, 28, (64, 64))
    pol.set_transforms(obs, act)
    losses = behaviour_clone(pol, obs, act, epochs=3, generator=torch.Generator().manual_seed(0))
    assert losses[-1] < 0.7 * losses[0]


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_mean_jvp_gives_torch_func_jvps_bits(activation: str) -> None:
    """The Fisher product's forward-mode pass (``policy.mean_jvp``, its forward pass computed
    once) against ``torch.func.jvp`` (the forward pass in every call): they must agree to the
    bit, or the speed-up would move every recorded learning curve."""
    from torch.func import functional_call, jvp

    torch.manual_seed(5)
    pol = GaussianMLPPolicy(9, 4, (32, 32), activation=activation)
    rng = np.random.default_rng(0)
    pol.set_transforms(rng.normal(1.0, 3.0, (50, 9)), rng.normal(0.0, 0.5, (50, 4)))
    obs = torch.randn(300, 9)
    params = {n: p.detach() for n, p in pol.named_parameters() if n != "log_std"}

    def mean(p):
        return functional_call(pol, p, (obs,))

    fast = pol.mean_jvp(obs)
    for _ in range(3):
        tangent = {n: torch.randn_like(p) for n, p in params.items()}
        _, expected = jvp(mean, (params,), (tangent,))
        assert torch.equal(fast(tangent), expected)
