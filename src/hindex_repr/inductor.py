"""The inductor backend: the encoder's forward pass compiled by ``torch.compile``.

``load_encoder(name, backend="inductor")`` compiles a private copy of the encoder (bf16 or fp32,
channels-last, frozen weights folded in) with torch's inductor compiler and routes no-grad
passes through it. It is the fast path for **EMA-BN on every layer** (stage 3's statistics
adaptation): inductor fuses each layer's batch mean and variance into one reduction kernel and
the normalisation, ReLU and residual add into one element-wise kernel, where OpenVINO's CPU plugin
runs them as separate passes with layout and precision reorders around each of the 53 layers
(``docs/encoders.md`` has the measurements).

EMA-BN runs in the functional form of ``hindex_repr.ema_export``: statistics and momenta are
inputs, so one compiled graph serves every batch, pausing included, and the updated statistics
are written back into the torch buffers. The EMA layers' affine parameters and statistics
arithmetic stay float32 in the bf16 copy.

Costs: the first batch of each new shape compiles (about a minute for a ResNet-50 on 2 CPU
cores; the compiled kernels are cached by torch on disk, by default under
``/tmp/torchinductor_$USER``), and it needs a C++ compiler on the CPU (Triton on a GPU). A run's
sampler calls the encoder with one batch size, so it compiles once or twice.
"""

from __future__ import annotations

import copy
import importlib.util
import shutil

import torch

from .ema_export import FunctionalEmaForward, TorchForward, ema_layers, pack_state, write_back
from .errors import ConfigError


def inductor_unavailable(device: str) -> str | None:
    """Why inductor cannot compile for ``device`` ('cpu' / 'cuda'), or None when it can."""
    if device == "cpu":
        if not any(shutil.which(c) for c in ("g++", "c++", "clang++")):
            return (
                "backend='inductor' compiles C++ kernels on the CPU and found no C++ compiler (g++, c++ "
                "or clang++) on PATH: install one (apt-get install g++) or use backend='openvino'"
            )
    elif device == "cuda":
        if importlib.util.find_spec("triton") is None:
            return "backend='inductor' on CUDA needs triton (pip install triton), or use backend='torch'"
    else:
        return f"backend='inductor' compiles for the CPU or CUDA, not {device}; use backend='torch' on {device}"
    return None


class _ChannelsLast(torch.nn.Module):
    """Casts the float32 input to the copy's dtype and channels-last layout inside the graph."""

    def __init__(self, inner: torch.nn.Module, dtype: torch.dtype) -> None:
        super().__init__()
        self.inner, self.dtype = inner, dtype

    def forward(self, x: torch.Tensor, *state: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        return self.inner(x.to(self.dtype).contiguous(memory_format=torch.channels_last), *state)


class InductorForward:
    """``torch.compile`` (inductor, frozen weights) of a copy of ``encoder``'s forward pass
    (preprocessed NCHW float32 -> features float32), functional in its EMA-BN statistics.

    The copy is taken now: weights changed later reach it through ``encoder.refresh_backend()``
    (which adapters and EMA-BN conversion call), as with OpenVINO.
    """

    def __init__(self, encoder: torch.nn.Module, precision: str = "fp32") -> None:
        if precision not in ("fp32", "bf16"):
            raise ConfigError(f"precision must be 'fp32' or 'bf16', not {precision!r}")
        self.precision = precision
        self.layers = ema_layers(encoder)
        dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        twin = copy.deepcopy(encoder).eval().requires_grad_(False)
        twin.to(dtype=dtype).to(memory_format=torch.channels_last)
        twin_layers = ema_layers(twin)
        for m in twin_layers:  # the statistics and their affine maps stay float32, as torch EMA-BN's
            m.float()
        if twin_layers:
            inner = FunctionalEmaForward(twin, twin_layers)
            inner.install()  # the copy is private: the traced layers stay in for good
        else:
            inner = TorchForward(twin)
        self.module = _ChannelsLast(inner, dtype).eval()
        self.compiled = torch.compile(self.module, dynamic=False, options={"freezing": True})
        self.device = next(encoder.parameters()).device

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        # Every input is made afresh under inference mode, whatever the caller's grad mode (no_grad or
        # inference_mode): dynamo guards on a tensor's dispatch keys, so mixed modes would compile twice.
        with torch.inference_mode():
            # and in one layout, the one the graph wants: strides are guarded too
            x = x.detach().to(self.device, torch.float32, memory_format=torch.channels_last, copy=True)
            if not self.layers:
                y, momenta = self.compiled(x), []
            else:
                momenta, state = pack_state(self.layers)
                y, new = self.compiled(x, state.to(self.device))
        if any(momenta):
            write_back(self.layers, momenta, new)
        return y.clone()  # a plain tensor again (inference tensors refuse in-place use outside that mode)
