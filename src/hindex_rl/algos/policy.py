"""Gaussian MLP policy (mjrl's): tanh MLP mean with fixed input/output transforms, learned log-std."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn


class GaussianMLPPolicy(nn.Module):
    """obs -> hidden (tanh) -> act; mean = net((obs - in_shift) / in_scale) * out_scale + out_shift.

    The last layer starts 100x smaller than PyTorch's default init (mjrl), so the initial
    mean is close to ``out_shift``. ``log_std`` is state independent and clamped at
    ``min_log_std`` after every update.

    ``input_norm="batchnorm"`` is CortexBench's ``BatchNormMLP`` (mjrl@83d35df
    ``FCNetworkWithBatchNorm``): a ``BatchNorm1d`` on the input (batch statistics in train mode,
    running ones in eval mode), a raw linear output, and no data transforms (``set_transforms``
    does nothing). It is for behaviour cloning: the NPG step's ``mean_jvp`` refuses it.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (256, 256),
        *,
        init_log_std: float | np.ndarray = 0.0,
        min_log_std: float = -3.0,
        activation: str = "tanh",
        input_norm: str = "standardise",
    ) -> None:
        super().__init__()
        acts = {"tanh": torch.tanh, "relu": torch.relu}
        if activation not in acts:
            raise ValueError(f"activation={activation!r}: use one of {sorted(acts)}")
        if input_norm not in ("standardise", "batchnorm"):
            raise ValueError(f"input_norm={input_norm!r}: use 'standardise' or 'batchnorm'")
        self.input_norm = input_norm
        self.activation = acts[activation]
        sizes = [obs_dim, *hidden, act_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))
        with torch.no_grad():
            self.layers[-1].weight.mul_(1e-2)
            self.layers[-1].bias.mul_(1e-2)
        self.register_buffer("in_shift", torch.zeros(obs_dim))
        self.register_buffer("in_scale", torch.ones(obs_dim))
        self.register_buffer("out_shift", torch.zeros(act_dim))
        self.register_buffer("out_scale", torch.ones(act_dim))
        init = np.array(np.broadcast_to(init_log_std, act_dim), dtype=np.float32)
        self.log_std = nn.Parameter(torch.from_numpy(init))
        self.min_log_std = float(min_log_std)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.input_bn = nn.BatchNorm1d(obs_dim) if input_norm == "batchnorm" else None
        self.clamp_log_std()

    def set_transforms(self, obs: np.ndarray, act: np.ndarray, *, min_scale: float = 1e-3) -> None:
        """Fix input/output standardisation from data (demo observations and actions).

        mjrl divides by ``std + 1e-8``; the std here is floored at ``min_scale`` so a feature
        that is constant in the demos cannot be blown up by 1e8 when it varies later. With
        ``input_norm="batchnorm"`` nothing is set (CortexBench's network has no transforms).
        """
        if self.input_bn is not None:
            return
        with torch.no_grad():
            self.in_shift.copy_(torch.as_tensor(obs.mean(0)))
            self.in_scale.copy_(torch.as_tensor(np.maximum(obs.std(0), min_scale)))
            self.out_shift.copy_(torch.as_tensor(act.mean(0)))
            self.out_scale.copy_(torch.as_tensor(np.maximum(act.std(0), min_scale)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Action mean."""
        if self.input_bn is not None:
            h = self.input_bn(obs)
            for layer in self.layers[:-1]:
                h = self.activation(layer(h))
            return self.layers[-1](h)
        h = (obs - self.in_shift) / (self.in_scale + 1e-8)
        for layer in self.layers[:-1]:
            h = self.activation(layer(h))
        return self.layers[-1](h) * self.out_scale + self.out_shift

    def mean_jvp(self, obs: torch.Tensor) -> Callable[[dict[str, torch.Tensor]], torch.Tensor]:
        """``tangent -> J tangent``: the mean's forward-mode derivative on ``obs`` along a tangent
        of the layers' weights and biases (keyed as in ``named_parameters()``).

        The forward pass runs once, here; each call reuses its activations. ``torch.func.jvp``
        recomputes them in every call, and the NPG step makes eleven (door, 20,000 samples: the
        product 2.2x faster). Each call computes what ``jvp`` computes, in its order: per layer
        ``addmm``'s forward derivative ``(b_t + h_t W^T) + h W_t^T`` (no ``h_t`` term at the
        input), then ``tanh_backward`` / ``threshold_backward`` of the activation, then the output
        scale; so the bits are ``jvp``'s (``tests/test_rl_algos.py``), and learning curves are too.
        """
        if self.input_bn is not None:
            raise ValueError("mean_jvp needs the standardised input: a BatchNorm-input policy is for BC only")
        derivative = {torch.tanh: torch.ops.aten.tanh_backward, torch.relu: _relu_jvp}[self.activation]
        with torch.no_grad():
            h = (obs - self.in_shift) / (self.in_scale + 1e-8)
            hidden = [h]
            for layer in self.layers[:-1]:
                h = self.activation(layer(h))
                hidden.append(h)
        weights = [layer.weight.detach() for layer in self.layers]
        last = len(self.layers) - 1

        def apply(tangent: dict[str, torch.Tensor]) -> torch.Tensor:
            with torch.no_grad():
                h_t = None
                for i, (h, w) in enumerate(zip(hidden, weights, strict=True)):
                    w_t, b_t = tangent[f"layers.{i}.weight"], tangent[f"layers.{i}.bias"]
                    z_t = b_t + h.mm(w_t.t()) if h_t is None else (b_t + h_t.mm(w.t())) + h.mm(w_t.t())
                    if i < last:
                        h_t = derivative(z_t, hidden[i + 1])
                return z_t * self.out_scale

        return apply

    def log_likelihood(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """log pi(act | obs) per sample."""
        z = (act - self(obs)) / torch.exp(self.log_std)
        return -0.5 * (z**2).sum(1) - self.log_std.sum() - 0.5 * self.act_dim * math.log(2 * math.pi)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Mean action, plus ``exp(log_std) * noise`` when standard-normal ``noise`` is given."""
        mean = self(obs)
        return mean if noise is None else mean + torch.exp(self.log_std) * noise

    def clamp_log_std(self) -> None:
        with torch.no_grad():
            self.log_std.clamp_(min=self.min_log_std)

    def flat_params(self) -> torch.Tensor:
        return nn.utils.parameters_to_vector(self.parameters()).detach().clone()

    def set_flat_params(self, flat: torch.Tensor) -> None:
        """Copy ``flat`` into the parameters, in place.

        In place, not ``nn.utils.vector_to_parameters``: that rebinds every parameter to a view
        into ``flat`` at an arbitrary offset, and BLAS kernels round differently for differently
        aligned weights, so a run resumed from a checkpoint (freshly allocated parameters) drifted
        from the uninterrupted one by an ulp per step (seen on hammer, 2% by iteration 40).
        """
        with torch.no_grad():
            offset = 0
            for p in self.parameters():
                n = p.numel()
                p.copy_(flat[offset : offset + n].view_as(p))
                offset += n
        if offset != flat.numel():
            raise ValueError(f"flat parameter vector has {flat.numel()} values, the policy {offset}")
        self.clamp_log_std()


def mean_kl(
    policy: GaussianMLPPolicy, obs: torch.Tensor, old_mean: torch.Tensor, old_log_std: torch.Tensor
) -> torch.Tensor:
    """Mean KL(old || new) between diagonal Gaussians (mjrl's formula)."""
    new_mean, new_log_std = policy(obs), policy.log_std
    old_std, new_std = torch.exp(old_log_std), torch.exp(new_log_std)
    num = (old_mean - new_mean) ** 2 + old_std**2 - new_std**2
    return (num / (2 * new_std**2 + 1e-8) + new_log_std - old_log_std).sum(1).mean()


def _relu_jvp(tangent: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """relu's forward derivative as autograd computes it (``threshold_backward`` at 0)."""
    return torch.ops.aten.threshold_backward(tangent, out, 0)
