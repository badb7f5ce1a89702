"""The encoder's forward pass in the form a compiled backend runs: EMA-BN statistics as data.

A compiled model cannot mutate torch buffers, so an encoder with ``EmaBatchNorm2d`` layers is
run *functionally*: ``(x, state) -> (features, new_statistics)``, every EMA layer's momentum (0
while paused) and running statistics packed in one vector (``pack_state``). The backend feeds the
layers' current statistics in and writes the updated ones back into their buffers after each
batch (``write_back``), so checkpoints, pausing, ``adaptive_state_dict`` and a later switch to
torch see the statistics torch EMA-BN would hold. OpenVINO converts this form once
(``hindex_repr.backends``); inductor compiles it (``hindex_repr.inductor``).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import torch

from .adapters.ema_bn import EmaBatchNorm2d


def ema_layers(encoder: torch.nn.Module) -> list[EmaBatchNorm2d]:
    """The encoder's EMA-BN layers, in module order (the order of the packed state)."""
    return [m for m in encoder.modules() if isinstance(m, EmaBatchNorm2d)]


def pack_state(layers: Sequence[EmaBatchNorm2d]) -> tuple[list[float], torch.Tensor]:
    """(momenta, state): each layer's momentum (0 while paused) and the float32 vector
    ``[m_0 .. m_{L-1}, mean_0, var_0, mean_1, var_1, ...]`` a functional forward takes."""
    momenta = [0.0 if m.paused else m.ema_momentum for m in layers]
    with torch.no_grad():
        parts = [t.detach().reshape(-1).float().cpu() for m in layers for t in (m.running_mean, m.running_var)]
        state = torch.cat([torch.tensor(momenta, dtype=torch.float32), *parts])
    return momenta, state


def write_back(layers: Sequence[EmaBatchNorm2d], momenta: Sequence[float], new: torch.Tensor) -> None:
    """Copy a functional forward's ``new_statistics`` (``[mean_0, var_0, ...]``) into the
    buffers of the layers that updated (momentum > 0), counting the batch as torch does."""
    with torch.no_grad():
        offset = 0
        for m, mom in zip(layers, momenta, strict=True):
            c = m.num_features
            if mom > 0:
                m.running_mean.copy_(new[offset : offset + c])
                m.running_var.copy_(new[offset + c : offset + 2 * c])
                m.num_batches_tracked.add_(1)
            offset += 2 * c


class TorchForward(torch.nn.Module):
    """The encoder's torch forward pass, detached from any installed backend (what is converted)."""

    def __init__(self, encoder: torch.nn.Module) -> None:
        super().__init__()
        self.encoder = encoder

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder.torch_forward(x)


class FunctionalEmaForward(torch.nn.Module):
    """``(x, state) -> (features, new_statistics)`` for ``encoder`` with EMA-BN ``layers``
    (``state`` and ``new_statistics`` as ``pack_state`` / ``write_back`` lay them out).

    While ``installed()`` (or for good after ``install()``), every EMA-BN layer of the encoder is
    swapped for a ``_TracedEmaBN`` that takes its statistics and momentum from this call's state
    instead of its buffers and hands the updated statistics back, computing what
    ``EmaBatchNorm2d.forward`` does: the biased batch variance and mean over (N, H, W), the EMA
    update, then normalisation with the updated statistics.
    """

    def __init__(self, encoder: torch.nn.Module, layers: Sequence[EmaBatchNorm2d]) -> None:
        super().__init__()
        self.encoder = encoder
        self.layers = list(layers)
        self.io: dict[str, Any] = {}
        self.offsets = []
        offset = len(self.layers)
        for m in self.layers:
            self.offsets.append(offset)
            offset += 2 * m.num_features

    def install(self) -> list[tuple[torch.nn.Module, str, torch.nn.Module]]:
        """Swap the traced layers in; returns the slots ``(parent, name, original)`` to restore."""
        ids = {id(m): k for k, m in enumerate(self.layers)}
        slots = [(parent, name, child) for parent in self.encoder.modules()
                 for name, child in parent.named_children() if id(child) in ids]  # fmt: skip
        for parent, name, child in slots:
            k = ids[id(child)]
            setattr(parent, name, _TracedEmaBN(child, k, self.offsets[k], self.io))
        return slots

    @contextmanager
    def installed(self) -> Iterator[None]:
        slots = self.install()
        try:
            yield
        finally:
            for parent, name, child in slots:
                setattr(parent, name, child)

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self.io.update(state=state, out={})
        y = self.encoder.torch_forward(x)
        out = self.io["out"]
        stats = torch.cat([t for k in range(len(self.layers)) for t in out[k]])
        # empty between calls: a compiler that guards on this dict's contents (dynamo) sees the same
        # dict at every call's entry and compiles once per input shape, and no tensor outlives its call
        self.io.clear()
        return y, stats


class _TracedEmaBN(torch.nn.Module):
    """One EMA-BN layer of a functional forward (see ``FunctionalEmaForward``)."""

    def __init__(self, layer: torch.nn.Module, index: int, offset: int, io: dict[str, Any]) -> None:
        super().__init__()
        self.layer, self.index, self.offset, self.io = layer, index, offset, io

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Every per-channel quantity stays (1, C, 1, 1): reductions with keepdim and broadcasts of
        # that shape keep OpenVINO's CPU plugin in its blocked layout (flat (C,) vectors cost
        # layout reorders around every layer: 1.7x slower in bf16, measured). Two-pass variance, as
        # torch computes it: E[x^2] - E[x]^2 would be faster but can cancel. (Means over (H, W)
        # first, then N, measured no faster.)
        k, c, o, layer = self.index, self.layer.num_features, self.offset, self.layer
        state = self.io["state"]
        m = state[k : k + 1].reshape(1, 1, 1, 1)
        mean0 = state[o : o + c].reshape(1, -1, 1, 1)
        var0 = state[o + c : o + 2 * c].reshape(1, -1, 1, 1)
        xf = x.float()
        var, mean = torch.var_mean(xf, dim=(0, 2, 3), correction=0, keepdim=True)
        new_mean = mean0 * (1 - m) + mean * m
        new_var = var0 * (1 - m) + var * m
        self.io["out"][k] = (new_mean.reshape(-1), new_var.reshape(-1))
        scale = layer.weight.float().reshape(1, -1, 1, 1) * torch.rsqrt(new_var + layer.eps)
        shift = layer.bias.float().reshape(1, -1, 1, 1) - new_mean * scale
        return (xf * scale + shift).to(x.dtype)
