"""Inference backends for encoders: torch (reference) or OpenVINO (fast CPU inference).

``load_encoder(name, backend="openvino")`` (or ``accelerate(encoder, "openvino")``) converts
the encoder's forward pass (preprocessed input -> features) into an OpenVINO model, compiles it
for the CPU and routes ``encoder(x)`` through it whenever no gradient is needed. Converted
models are cached under ``$HINDEX_HOME/openvino/<fingerprint>/``; the fingerprint is the
sha256 of the encoder's state (weights, adapter, frozen BN statistics), its input size, its
EMA-BN layout and the OpenVINO version, so a change to any of them converts again and a
cached model can never serve other weights.

EMA BatchNorm (H-InDex stage 3) runs on the fast path too, exactly: an encoder with
``EmaBatchNorm2d`` layers is exported *functionally* — the frames, every EMA layer's momentum
(0 while paused) and running statistics go in; the features and the updated statistics come
out and are written back into the torch buffers after each batch. So checkpoints, pausing,
``adaptive_state_dict`` and a later switch to torch all see the same statistics, and fp32
features and statistics equal the torch EMA path (``tests/test_backends.py``, 1e-5).

What the backend cannot do, torch does: passes that need gradients
(``torch.is_grad_enabled()`` inside ``forward``) and non-float32 inputs run in torch.

``backend="auto"`` picks OpenVINO on CPU when the ``openvino`` extra is installed, else torch;
``encoder.backend_info()`` says which runs and why (it is recorded in run configs).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from .adapters.ema_bn import EmaBatchNorm2d
from .errors import ConfigError
from .io import hindex_home
from .tensors import tensors_digest

Backend = Literal["torch", "openvino", "auto"]
Precision = Literal["fp32", "bf16"]
BACKENDS = ("torch", "openvino", "auto")
EXPORT_VERSION = 3
"""Version of the export code (part of the fingerprint): a change to what is exported converts again."""


def openvino_available() -> bool:
    """Whether the ``openvino`` extra is importable."""
    try:
        import openvino  # noqa: F401
    except ImportError:
        return False
    return True


def fingerprint(encoder: torch.nn.Module, precision: Precision) -> str:
    """Identity of a converted model: the encoder's state, input size, precision, EMA-BN layout
    and OpenVINO version. EMA layers' running statistics are inputs of the converted model, not
    constants in it, so they are left out: the model converted once serves the whole run."""
    import openvino

    ema = ema_layer_names(encoder)
    skip = {f"{n}.{b}" for n in ema for b in ("running_mean", "running_var", "num_batches_tracked")}
    h = hashlib.sha256()
    h.update(tensors_digest({k: v for k, v in encoder.state_dict().items() if k not in skip}).encode())
    h.update(f"|{type(encoder).__name__}|{encoder.cfg.name}|{encoder.input_size}|{precision}|".encode())
    h.update(f"ema:{','.join(ema)}|export:{EXPORT_VERSION}|".encode())
    h.update(openvino.__version__.encode())
    return h.hexdigest()


def ema_layer_names(encoder: torch.nn.Module) -> list[str]:
    """Qualified names (in ``encoder.state_dict()``) of its EMA-BN layers, in module order."""
    return [name for name, m in encoder.named_modules() if isinstance(m, EmaBatchNorm2d)]


class OpenVINOForward:
    """A compiled OpenVINO model of ``encoder.forward`` (preprocessed NCHW float32 -> features).

    With EMA-BN layers in the encoder the model is functional in their statistics (see the
    module docstring): each call feeds the layers' current momenta (0 when paused) and running
    statistics, and writes the updated statistics back into the layers' torch buffers.
    """

    def __init__(self, encoder: torch.nn.Module, precision: Precision = "fp32", *, cache: Path | None = None) -> None:
        import openvino as ov

        if precision not in ("fp32", "bf16"):
            raise ConfigError(f"precision must be 'fp32' or 'bf16', not {precision!r}")
        self.precision = precision
        self.fingerprint = fingerprint(encoder, precision)
        self.layers = [m for m in encoder.modules() if isinstance(m, EmaBatchNorm2d)]
        folder = (cache or hindex_home() / "openvino") / self.fingerprint
        xml = folder / "model.xml"
        core = ov.Core()
        self.converted = not xml.is_file()
        if self.converted:
            model = _convert(encoder, self.layers)
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f".model.{os.getpid()}.xml"
            ov.save_model(model, tmp, compress_to_fp16=False)
            os.replace(tmp.with_suffix(".bin"), folder / "model.bin")
            os.replace(tmp, xml)  # the .xml last: its presence means the pair is complete
        hint = "bf16" if precision == "bf16" else "f32"
        self.compiled = core.compile_model(core.read_model(xml), "CPU", {"INFERENCE_PRECISION_HINT": hint})
        self.path = xml

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        arr = np.ascontiguousarray(x.detach().to("cpu", torch.float32).numpy())
        if not self.layers:
            return torch.from_numpy(np.asarray(self.compiled(arr)[0], np.float32))
        # one packed input and one packed output for every layer's momentum and statistics: 2 tensors
        # cross the boundary per call instead of 107 each way
        momenta = [0.0 if m.paused else m.ema_momentum for m in self.layers]
        with torch.no_grad():
            state = torch.cat([torch.tensor(momenta), *[t.detach().reshape(-1).float() for m in self.layers
                               for t in (m.running_mean, m.running_var)]])  # fmt: skip
        out = self.compiled([arr, state.numpy()])
        if any(momenta):
            new = torch.from_numpy(np.asarray(out[1]))
            with torch.no_grad():
                offset = 0
                for k, m in enumerate(self.layers):
                    c = m.num_features
                    if momenta[k] > 0:
                        m.running_mean.copy_(new[offset : offset + c])
                        m.running_var.copy_(new[offset + c : offset + 2 * c])
                        m.num_batches_tracked.add_(1)
                    offset += 2 * c
        return torch.from_numpy(np.asarray(out[0], np.float32))


def _convert(encoder: torch.nn.Module, layers: list) -> Any:
    """``ov.Model`` of the encoder's torch forward pass in eval mode (EMA layers functional)."""
    import openvino as ov

    size = encoder.input_size
    example = torch.zeros(2, 3, size, size)
    was_training = encoder.training
    encoder.eval()
    import warnings

    try:
        # OpenVINO's converter traces with torch.jit, which warns that jit is deprecated: not the
        # user's concern, and not what they can act on.
        with torch.no_grad(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=FutureWarning, module=r"torch\.jit")
            if not layers:
                return ov.convert_model(_TorchForward(encoder), example_input=example, input=[(-1, 3, size, size)])
            wrapper = _FunctionalEmaForward(encoder, layers)
            state = torch.cat([torch.full((len(layers),), 0.1),
                               *[t.float() for m in layers for t in (m.running_mean, m.running_var)]])  # fmt: skip
            with wrapper.installed():
                return ov.convert_model(wrapper, example_input=(example, state), input=[(-1, 3, size, size),
                                                                                       tuple(state.shape)])  # fmt: skip
    finally:
        encoder.train(was_training)


class _TorchForward(torch.nn.Module):
    """The encoder's torch forward pass, detached from any installed backend (what is converted)."""

    def __init__(self, encoder: torch.nn.Module) -> None:
        super().__init__()
        self.encoder = encoder

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder.torch_forward(x)


class _FunctionalEmaForward(torch.nn.Module):
    """``(x, state) -> (features, new_statistics)``, every EMA layer's momentum and statistics
    packed in one vector: ``state = [m_0 .. m_{L-1}, mean_0, var_0, mean_1, var_1, ...]`` and
    ``new_statistics = [new_mean_0, new_var_0, ...]``.

    While ``installed()``, every EMA-BN layer of the encoder is swapped for a ``_TracedEmaBN``
    that takes its statistics and momentum from this call's state instead of its buffers and
    hands the updated statistics back, computing what ``EmaBatchNorm2d.forward`` does: the biased
    batch variance and mean over (N, H, W), the EMA update, then normalisation with the updated
    statistics.
    """

    def __init__(self, encoder: torch.nn.Module, layers: list) -> None:
        super().__init__()
        self.encoder = encoder
        self.layers = layers
        self.io: dict[str, Any] = {}
        self.offsets = []
        offset = len(layers)
        for m in layers:
            self.offsets.append(offset)
            offset += 2 * m.num_features

    @contextmanager
    def installed(self) -> Iterator[None]:
        ids = {id(m): k for k, m in enumerate(self.layers)}
        slots = [(parent, name, child) for parent in self.encoder.modules()
                 for name, child in parent.named_children() if id(child) in ids]  # fmt: skip
        for parent, name, child in slots:
            k = ids[id(child)]
            setattr(parent, name, _TracedEmaBN(child, k, self.offsets[k], self.io))
        try:
            yield
        finally:
            for parent, name, child in slots:
                setattr(parent, name, child)

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self.io.update(state=state, out={})
        y = self.encoder.torch_forward(x)
        out = self.io["out"]
        return y, torch.cat([t for k in range(len(self.layers)) for t in out[k]])


class _TracedEmaBN(torch.nn.Module):
    """One EMA-BN layer during functional export (see ``_FunctionalEmaForward``)."""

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
        scale = layer.weight.reshape(1, -1, 1, 1) * torch.rsqrt(new_var + layer.eps)
        shift = layer.bias.reshape(1, -1, 1, 1) - new_mean * scale
        return (xf * scale + shift).to(x.dtype)


def resolve_backend(backend: Backend, device: torch.device | str | None) -> tuple[str, str]:
    """(backend that will run, why) for a request; raises ``ConfigError`` on an impossible one."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {BACKENDS}, not {backend!r}")
    dev = torch.device(device or "cpu").type
    if backend == "torch":
        return "torch", "requested"
    if backend == "openvino":
        if dev != "cpu":
            raise ConfigError(f"the openvino backend runs on the CPU, not {dev}; use backend='torch' on {dev}")
        if not openvino_available():
            raise ConfigError("backend='openvino' needs the openvino extra: pip install 'hindex-dex[openvino]'")
        return "openvino", "requested"
    if dev == "cpu" and openvino_available():
        return "openvino", "auto: CPU with openvino installed"
    return "torch", "auto: " + ("openvino is not installed" if dev == "cpu" else f"device {dev}")


def accelerate(encoder: Any, backend: Backend = "openvino", precision: Precision = "fp32") -> Any:
    """Route ``encoder``'s no-grad forward passes through ``backend`` (in place); returns it."""
    chosen, why = resolve_backend(backend, encoder.device)
    encoder.detach_backend()
    if chosen == "openvino":
        fwd = OpenVINOForward(encoder, precision)
        encoder.set_backend(fwd, {
            "backend": "openvino",
            "precision": precision,
            "reason": why,
            "fingerprint": fwd.fingerprint,
            "converted_now": fwd.converted,
            "ema_bn_layers": len(fwd.layers),
        })  # fmt: skip
    else:
        encoder.set_backend(None, {"backend": "torch", "reason": why})
    return encoder


def refresh_backend(encoder: Any) -> Any:
    """``encoder.refresh_backend()`` for any module (a no-op for one without a backend)."""
    if hasattr(encoder, "refresh_backend"):
        encoder.refresh_backend()
    return encoder
