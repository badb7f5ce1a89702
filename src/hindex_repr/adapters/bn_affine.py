"""BatchNorm-affine-only adaptation: freeze everything but BN's weight/bias, keep BN statistics.

Stage 2 of H-InDex updates only the affine parameters (gamma, beta) of the encoder's
BatchNorm layers while their running statistics stay frozen (BN layers run in eval mode
even while the rest of the model trains), as the released code does.
"""

from __future__ import annotations

import types
from collections.abc import Iterator
from dataclasses import dataclass

from torch import nn
from torch.nn.modules.batchnorm import _BatchNorm


@dataclass(frozen=True)
class AdapterStats:
    """Parameter budget of a BN-affine adapter."""

    trainable: int
    """Parameters left trainable (the BN weights and biases)."""
    total: int
    """All parameters of the model passed in."""
    bn_layers: int

    @property
    def fraction(self) -> float:
        return self.trainable / self.total if self.total else 0.0

    def __str__(self) -> str:
        return (
            f"{self.trainable:,} of {self.total:,} parameters trainable "
            f"({100 * self.fraction:.3f}%) in {self.bn_layers} BatchNorm layers"
        )


def trunk_of(model: nn.Module) -> nn.Module:
    """The network whose BN layers adapters address: an Encoder's trunk (its ``trunk`` module),
    else the model itself."""
    trunk = getattr(model, "trunk", None)
    return trunk if isinstance(trunk, nn.Module) and trunk is not model else model


def bn_layers(model: nn.Module) -> Iterator[tuple[str, _BatchNorm]]:
    """``(qualified name, layer)`` of every BatchNorm layer with affine parameters, at any depth."""
    for name, m in trunk_of(model).named_modules():
        if isinstance(m, _BatchNorm) and m.affine:
            yield name, m


def freeze_all_but_bn_affine(model: nn.Module, *, freeze_bn_stats: bool = True) -> AdapterStats:
    """Make only BatchNorm ``weight``/``bias`` trainable; by default also pin BN statistics.

    With ``freeze_bn_stats`` every BN layer stays in eval mode whatever ``model.train()``
    is called with, so a training loop cannot update running statistics by accident
    (undo with ``unfreeze_bn_stats``). Returns the parameter budget.
    """
    root = trunk_of(model)
    for p in root.parameters():
        p.requires_grad_(False)
    n_layers, trainable = 0, 0
    for _, m in bn_layers(root):
        n_layers += 1
        for p in (m.weight, m.bias):
            p.requires_grad_(True)
            trainable += p.numel()
        if freeze_bn_stats:
            m.train = types.MethodType(_stay_in_eval, m)  # type: ignore[method-assign]
            m.training = False
    if n_layers == 0:
        raise ValueError(
            f"{type(root).__name__} has no affine BatchNorm layers, so a BN-affine adapter "
            "has nothing to train (ViT encoders use LayerNorm)"
        )
    total = sum(p.numel() for p in root.parameters())
    return AdapterStats(trainable=trainable, total=total, bn_layers=n_layers)


def unfreeze_bn_stats(model: nn.Module) -> None:
    """Let BN layers follow ``train()``/``eval()`` again (undoes ``freeze_bn_stats``)."""
    for _, m in bn_layers(model):
        m.__dict__.pop("train", None)


def bn_stats_frozen(model: nn.Module) -> bool:
    """True if every BN layer is pinned to eval mode by ``freeze_all_but_bn_affine``."""
    layers = [m for _, m in bn_layers(model)]
    return bool(layers) and all("train" in m.__dict__ for m in layers)


def _stay_in_eval(self: nn.Module, mode: bool = True) -> nn.Module:
    # Module.train() recurses through children by calling child.train(mode); this
    # instance-level override keeps the BN layer (it has no children) in eval mode.
    self.training = False
    return self


def weights_changed(model: nn.Module) -> None:
    """Tell an encoder its weights or BatchNorm layout changed: it re-converts its inference
    backend, if one is installed (``Encoder.refresh_backend``); other modules need nothing."""
    refresh = getattr(model, "refresh_backend", None)
    if callable(refresh):
        refresh()
