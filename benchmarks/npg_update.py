"""The state DAPG update's hot loops, before and after, in one run, with a bit-for-bit check.

1. The Fisher-vector product (11 per update: the CG steps and the step size): its forward-mode
   pass by a fresh ``torch.func.jvp`` per product, which recomputes the policy's forward pass
   each time (before), against ``GaussianMLPPolicy.mean_jvp``, whose forward pass runs once per
   update (after). Door's sizes: a (256, 256) tanh policy, 39 -> 28, 20,000 samples.
2. The value baseline's fit (2 epochs of minibatches of 64 over 20,000 samples, one thread):
   torch's per-tensor Adam loop (the library's) against ``foreach`` Adam, measured and dropped.

Each pair is timed interleaved ``--repeats`` times (medians; this shared machine's speed drifts)
and checked for identical results: a speed-up must not move a learning curve.

    python benchmarks/npg_update.py --repeats 5
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

from hindex_rl.algos import GaussianMLPPolicy, fisher_vector_product
from hindex_rl.algos.value import ValueBaseline


def jvp_product(policy: GaussianMLPPolicy, obs: torch.Tensor, damping: float):
    """The Fisher product as it was: the closed form with a fresh ``jvp`` per product."""
    from torch.func import functional_call, jvp, vjp

    params = {n: p.detach() for n, p in policy.named_parameters() if n != "log_std"}
    names, sizes, k = list(params), [p.numel() for p in params.values()], policy.act_dim

    def mean(p):
        return functional_call(policy, p, (obs,))

    _, mean_vjp = vjp(mean, params)
    var = torch.exp(2 * policy.log_std.detach())
    weight = 2.0 / (2 * var + 1e-8) / len(obs)
    log_std_block = 4 * var * (2 * var - 1e-8) / (2 * var + 1e-8) ** 2

    def fvp(v: torch.Tensor) -> torch.Tensor:
        tangent = {n: t.view_as(params[n]) for n, t in zip(names, torch.split(v[k:], sizes), strict=True)}
        _, jv = jvp(mean, (params,), (tangent,))
        (back,) = mean_vjp(jv * weight)
        return torch.cat([log_std_block * v[:k], *[back[n].reshape(-1) for n in names]]) + damping * v

    return fvp


def time_products(make, policy, obs, vs) -> tuple[float, torch.Tensor]:
    """Seconds per product over ``vs`` (the set-up included: one update pays it once)."""
    t0 = time.perf_counter()
    fvp = make(policy, obs, 1e-4)
    out = torch.stack([fvp(v) for v in vs])
    return (time.perf_counter() - t0) / len(vs), out


def time_fit(foreach: bool, obs: list[np.ndarray], rets: list[np.ndarray]) -> tuple[float, torch.Tensor]:
    torch.manual_seed(0)
    vb = ValueBaseline(obs[0].shape[1])
    vb.optimizer = torch.optim.Adam(vb.net.parameters(), lr=1e-3, weight_decay=1e-3, foreach=foreach)
    torch.manual_seed(1)
    t0 = time.perf_counter()
    vb.fit(obs, rets, minibatches="mjrl")
    return time.perf_counter() - t0, torch.cat([p.detach().reshape(-1) for p in vb.parameters()])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--samples", type=int, default=20_000)
    args = ap.parse_args()
    warnings.filterwarnings("ignore", category=FutureWarning, module=r"torch\.jit")
    torch.manual_seed(0)
    policy = GaussianMLPPolicy(39, 28, (256, 256))
    obs = torch.randn(args.samples, 39)
    vs = [torch.randn(sum(p.numel() for p in policy.parameters())) for _ in range(11)]
    paths = [np.random.default_rng(i).standard_normal((200, 39)) for i in range(args.samples // 200)]
    rets = [np.random.default_rng(10_000 + i).standard_normal(200) * 50 for i in range(len(paths))]

    cases = {
        "Fisher-vector product (11 per update)": (
            lambda: time_products(jvp_product, policy, obs, vs),
            lambda: time_products(fisher_vector_product, policy, obs, vs),
            "ms per product",
            1e3,
        ),
        "value baseline fit (one per update; foreach measured and dropped)": (
            lambda: time_fit(False, paths, rets),
            lambda: time_fit(True, paths, rets),
            "s per fit",
            1.0,
        ),
    }
    rows = []
    for name, (before, after, unit, scale) in cases.items():
        times: dict[str, list[float]] = {"before": [], "after": []}
        same = True
        for _ in range(args.repeats):
            tb, rb = before()
            ta, ra = after()
            times["before"].append(tb)
            times["after"].append(ta)
            same &= torch.equal(rb, ra)
        b, a = float(np.median(times["before"])), float(np.median(times["after"]))
        rows.append({
            "step": name, "unit": unit, "before": round(b * scale, 3), "after": round(a * scale, 3),
            "speed-up": round(b / a, 2), "identical_results": same,
        })  # fmt: skip
        print(rows[-1], flush=True)
    write_results(
        "npg_update",
        rows,
        "State DAPG update: the Fisher product's forward pass and the value fit's Adam, before and after",
        notes=[
            "Fisher product: before = a fresh torch.func.jvp per product (the forward pass recomputed each "
            "time), after = GaussianMLPPolicy.mean_jvp (the forward pass once per update, then jvp's own "
            "formulas), the library's since this change.",
            "Value fit: before = torch's per-tensor Adam loop (the library's), after = foreach Adam, which gained "
            "nothing here and is not in the library.",
            f"Door's sizes: (256, 256) tanh policy 39 -> 28, {args.samples} samples, 11 products per update "
            "(10 CG steps and the step size); value fit: (128, 128) ReLU MLP, 2 epochs of 64-sample minibatches "
            "(mjrl's draws), one thread.",
            f"Medians of {args.repeats} interleaved (before, after) pairs; identical_results: every pair's "
            "outputs (products; fitted weights) equal to the bit.",
            "Torch threads: the machine's default for the product (2 here), one for the fit (as the trainer runs it).",
        ],
    )


if __name__ == "__main__":
    main()
