"""A user's own encoder for the `package.module:factory` route (used by test_bench)."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class TinyCnn(nn.Module):
    """A small BatchNorm CNN with its own preprocessing: uint8 NHWC frames -> 16 features."""

    feature_dim = 16
    pretrained = False

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.net = nn.Sequential(
            nn.Conv2d(3, 8, 5, stride=4), nn.BatchNorm2d(8), nn.ReLU(), nn.Conv2d(8, 16, 3, stride=2),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        )  # fmt: skip

    def preprocess(self, frames: np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(frames)).float() / 255.0
        return (x[None] if x.ndim == 3 else x).permute(0, 3, 1, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def tiny_cnn() -> nn.Module:
    return TinyCnn()


def undeclared_cnn() -> nn.Module:
    """A factory encoder that does not say whether it is pretrained (no ``pretrained`` attribute)."""
    net = TinyCnn()
    net.__class__ = type("UndeclaredCnn", (nn.Module,), {"feature_dim": 16, "preprocess": TinyCnn.preprocess,
                                                         "forward": TinyCnn.forward})  # fmt: skip
    return net


def raising_factory() -> nn.Module:
    raise RuntimeError("checkpoint server down")


not_callable = 42
