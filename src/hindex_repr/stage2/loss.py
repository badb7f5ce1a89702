"""Perceptual reconstruction loss (Johnson et al. 2016) as H-InDex / TTP use it.

Terms: pixels and frozen-VGG16 activations relu1_2, relu2_2, relu3_2, relu4_2, relu5_2. Each
term is an MSE divided by a running mean of itself (momentum 0.01), so all terms count about
equally whatever their scale; the loss is their sum. ``perceptual="pixel"`` keeps the pixel
term only (no VGG weights needed).
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
import torchvision
from torch import nn

from ..cfg import IMAGENET_MEAN, IMAGENET_STD, Source

VGG16_SOURCE = Source("url", "https://download.pytorch.org/models/vgg16-397923af.pth", sha256="397923af")
# indices of relu1_2, relu2_2, relu3_2, relu4_2, relu5_2 in torchvision's vgg16().features
VGG_LAYERS = (3, 8, 13, 20, 27)
Perceptual = Literal["vgg16", "pixel"]
RELEASE_LOSS_MEAN = (0.1966, 0.8725, 3.4260, 7.4396, 4.1430, 1.1304)
"""The release's starting running means of its six terms (pixels, relu1_2 ... relu5_2):
``stage2_adapt/lib/core/perceptual_loss.py``, ``PerceptualLoss.__init__`` (~line 59)."""


def load_vgg16_features(weights: str | None = "official") -> nn.Module:
    """torchvision VGG16 ``features`` up to relu5_2, frozen, with ImageNet weights.

    ``"official"`` goes through hindex's cache / checksum / offline rules
    (``$HINDEX_HOME/downloads/vgg16/vgg16-397923af.pth``); a path loads a local file;
    ``None`` gives random weights (for timing only).
    """
    from ..tensors import load_torch_checkpoint
    from ..weights import fetch_file

    net = torchvision.models.vgg16(weights=None).features[: VGG_LAYERS[-1] + 1]
    if weights is not None:
        path = fetch_file("vgg16", (VGG16_SOURCE,))[0] if weights == "official" else weights
        sd = load_torch_checkpoint(path)
        net.load_state_dict(
            {
                k[len("features.") :]: v
                for k, v in sd.items()
                if k.startswith("features.") and int(k.split(".")[1]) <= VGG_LAYERS[-1]
            }
        )
    net.requires_grad_(False)
    return net.eval()


class PerceptualLoss(nn.Module):
    """Sum of running-mean-normalised MSE terms between reconstruction and target ([0, 1] RGB)."""

    def __init__(
        self,
        perceptual: Perceptual = "vgg16",
        *,
        vgg_weights: str | None = "official",
        momentum: float = 0.01,
        vgg_input: str = "imagenet",
        loss_init: str = "first_batch",
    ) -> None:
        super().__init__()
        if perceptual not in ("vgg16", "pixel"):
            raise ValueError(f"perceptual must be 'vgg16' or 'pixel', not {perceptual!r}")
        if vgg_input not in ("imagenet", "raw") or loss_init not in ("first_batch", "release"):
            raise ValueError(f"vgg_input={vgg_input!r} / loss_init={loss_init!r}: see AdaptConfig")
        self.vgg = load_vgg16_features(vgg_weights) if perceptual == "vgg16" else None
        n_terms = 1 + (len(VGG_LAYERS) if self.vgg is not None else 0)
        self.vgg_input = vgg_input
        init = torch.tensor(RELEASE_LOSS_MEAN[:n_terms]) if loss_init == "release" else torch.zeros(n_terms)
        self.register_buffer("running", init)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        self.momentum = momentum
        self.last_raw = float("nan")

    def train(self, mode: bool = True) -> PerceptualLoss:
        super().train(mode)
        if self.vgg is not None:
            self.vgg.eval()  # the VGG stays frozen, BN-free, in eval
        return self

    def terms(self, pred: torch.Tensor, target: torch.Tensor) -> list[torch.Tensor]:
        out = [F.mse_loss(pred, target)]
        if self.vgg is not None:
            if self.vgg_input == "raw":  # the release feeds [0, 1] images to its VGG unnormalised
                a, b = pred, target
            else:
                a, b = (pred - self.mean) / self.std, (target - self.mean) / self.std
            idx = 0
            for i, layer in enumerate(self.vgg):
                a, b = layer(a), layer(b)
                if i == VGG_LAYERS[idx]:
                    out.append(F.mse_loss(a, b))
                    idx += 1
        return out

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        terms = self.terms(pred, target)
        self.last_raw = float(sum(t.detach() for t in terms))
        """Sum of the unnormalised terms of the last call (what a loss curve should show)."""
        with torch.no_grad():
            values = torch.stack([t.detach() for t in terms])
            first = self.running == 0
            self.running.copy_(torch.where(first, values, (1 - self.momentum) * self.running + self.momentum * values))
        return sum(t / (r + 1e-12) for t, r in zip(terms, self.running, strict=True))
