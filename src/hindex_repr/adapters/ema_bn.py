"""EMA BatchNorm (H-InDex stage 3): running statistics follow the observation stream.

On every forward pass, in train or eval mode and without gradient, each converted layer
updates ``running <- (1 - m) * running + m * batch`` with the batch mean and the **biased**
batch variance over (N, H, W) — the released code's choice, which also keeps a batch of one
1x1 map finite — and then normalises with the updated statistics. m = 0 is exactly the
frozen eval-mode BatchNorm.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from .bn_affine import trunk_of, weights_changed

Scope = Literal["all", "stem"]


class EmaBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose running statistics are an EMA of the batches it sees.

    ``ema_momentum`` is the weight of the new batch (H-InDex's m). ``paused`` stops
    updates (e.g. for evaluation rollouts) without changing the normalisation.
    """

    def __init__(self, num_features: int, ema_momentum: float, eps: float = 1e-5) -> None:
        super().__init__(num_features, eps=eps)
        self.ema_momentum = _check_momentum(ema_momentum)
        self.paused = False

    @classmethod
    def from_bn(cls, bn: nn.BatchNorm2d, ema_momentum: float) -> EmaBatchNorm2d:
        """Wrap an existing layer, sharing its parameter and buffer tensors (no copy)."""
        if not (bn.affine and bn.track_running_stats):
            raise ValueError(f"EMA BatchNorm needs an affine layer with running stats, got {bn}")
        new = cls.__new__(cls)
        nn.Module.__init__(new)
        new.num_features, new.eps, new.momentum = bn.num_features, bn.eps, bn.momentum
        new.affine, new.track_running_stats = True, True
        new.weight, new.bias = bn.weight, bn.bias
        new.register_buffer("running_mean", bn.running_mean)
        new.register_buffer("running_var", bn.running_var)
        new.register_buffer("num_batches_tracked", bn.num_batches_tracked)
        new.ema_momentum = _check_momentum(ema_momentum)
        new.paused = False
        new.training = bn.training
        return new

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self._check_input_dim(x)
        m = self.ema_momentum
        if m > 0 and not self.paused:
            with torch.no_grad():
                var, mean = torch.var_mean(x.float(), dim=(0, 2, 3), correction=0)
                self.running_mean.mul_(1 - m).add_(mean.to(self.running_mean.dtype), alpha=m)
                self.running_var.mul_(1 - m).add_(var.to(self.running_var.dtype), alpha=m)
                self.num_batches_tracked.add_(1)
        return F.batch_norm(x, self.running_mean, self.running_var, self.weight, self.bias, False, 0.0, self.eps)

    def extra_repr(self) -> str:
        return f"{self.num_features}, eps={self.eps}, ema_momentum={self.ema_momentum}" + (
            ", paused" if self.paused else ""
        )


def convert_to_ema_bn(
    model: nn.Module, momentum: float, *, scope: Scope = "all", allow_empty: bool = False
) -> nn.Module:
    """Replace BatchNorm2d layers with ``EmaBatchNorm2d`` in place; returns ``model``.

    ``scope="all"`` converts every BN layer at every depth (the paper's equations; 53 in a
    ResNet-50). ``scope="stem"`` reproduces the released H-InDex code, whose module swap
    only replaced the trunk's top-level ``bn1`` (nested layers kept frozen statistics).
    A model without BatchNorm raises unless ``allow_empty=True``.
    """
    _check_momentum(momentum)
    if scope not in ("all", "stem"):
        raise ValueError(f"scope must be 'all' or 'stem', not {scope!r}")
    root = trunk_of(model)
    count = 0
    for parent, name, child in list(_bn_slots(root, recursive=scope == "all")):
        if isinstance(child, EmaBatchNorm2d):
            child.ema_momentum = momentum
        else:
            setattr(parent, name, EmaBatchNorm2d.from_bn(child, momentum))
        count += 1
    if count:
        weights_changed(model)  # a compiled model takes the EMA layers' statistics as inputs now
    if count == 0 and not allow_empty:
        raise ValueError(
            f"{type(root).__name__} has no BatchNorm2d layers to convert (ViT encoders use "
            "LayerNorm); pass allow_empty=True to accept this"
        )
    model.ema_bn_settings = {"momentum": float(momentum), "scope": scope}
    return model


def ema_bn_settings(model: nn.Module) -> dict[str, float | str]:
    """``{"momentum", "scope"}`` the model's BatchNorm was converted with (``convert_to_ema_bn``;
    ``load_encoder(momentum=, ema_scope=)``), momentum 0 and scope ``all`` for a model never converted."""
    return dict(getattr(model, "ema_bn_settings", None) or {"momentum": 0.0, "scope": "all"})


def revert_ema_bn(model: nn.Module) -> nn.Module:
    """Turn every ``EmaBatchNorm2d`` back into a plain BatchNorm2d with its current statistics."""
    for parent, name, child in list(_bn_slots(trunk_of(model), recursive=True)):
        if isinstance(child, EmaBatchNorm2d):
            bn = nn.BatchNorm2d(child.num_features, eps=child.eps, momentum=child.momentum)
            bn.weight, bn.bias = child.weight, child.bias
            bn.running_mean, bn.running_var = child.running_mean, child.running_var
            bn.num_batches_tracked = child.num_batches_tracked
            bn.train(child.training)
            setattr(parent, name, bn)
    weights_changed(model)  # frozen statistics again: constants in a compiled model
    model.ema_bn_settings = None
    return model


def ema_bn_layers(model: nn.Module) -> list[EmaBatchNorm2d]:
    """All EMA-BN layers of a model (empty if none was converted)."""
    return [m for m in trunk_of(model).modules() if isinstance(m, EmaBatchNorm2d)]


@contextmanager
def ema_bn_paused(model: nn.Module) -> Iterator[nn.Module]:
    """Within the block, EMA-BN layers normalise but do not update their statistics."""
    layers = ema_bn_layers(model)
    before = [m.paused for m in layers]
    for m in layers:
        m.paused = True
    try:
        yield model
    finally:
        for m, was in zip(layers, before, strict=True):
            m.paused = was


def _bn_slots(root: nn.Module, *, recursive: bool) -> Iterator[tuple[nn.Module, str, nn.BatchNorm2d]]:
    parents = root.modules() if recursive else [root]
    for parent in parents:
        for name, child in parent.named_children():
            if isinstance(child, nn.BatchNorm2d):
                yield parent, name, child


def _check_momentum(m: float) -> float:
    if not isinstance(m, int | float) or not 0.0 <= float(m) <= 1.0:
        raise ValueError(f"EMA-BN momentum must be a number in [0, 1], got {m!r}")
    return float(m)
