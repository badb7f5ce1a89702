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

from .errors import ConfigError
from .io import hindex_home, tensors_digest

Backend = Literal["torch", "openvino", "auto"]
Precision = Literal["fp32", "bf16"]
BACKENDS = ("torch", "openvino", "auto")
EXPORT_VERSION = 2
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
    from .adapters.ema_bn import EmaBatchNorm2d

    return [name for name, m in encoder.named_modules() if isinstance(m, EmaBatchNorm2d)]


class OpenVINOForward:
    """A compiled OpenVINO model of ``encoder.forward`` (preprocessed NCHW float32 -> features).

    With EMA-BN layers in the encoder the model is functional in their statistics (see the
    module docstring): each call feeds the layers' current momenta (0 when paused) and running
    statistics, and writes the updated statistics back into the layers' torch buffers.
    """

    def __init__(self, encoder: torch.nn.Module, precision: Precision = "fp32", *, cache: Path | None = None) -> None:
        import openvino as ov

        from .adapters.ema_bn import EmaBatchNorm2d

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
        momenta = np.array([0.0 if m.paused else m.ema_momentum for m in self.layers], np.float32)
        stats = []
        for m in self.layers:
            stats += [m.running_mean.detach().to("cpu", torch.float32).numpy(),
                      m.running_var.detach().to("cpu", torch.float32).numpy()]  # fmt: skip
        out = self.compiled([arr, momenta, *stats])
        with torch.no_grad():
            for k, m in enumerate(self.layers):
                if momenta[k] > 0:
                    m.running_mean.copy_(torch.from_numpy(np.asarray(out[1 + 2 * k])))
                    m.running_var.copy_(torch.from_numpy(np.asarray(out[2 + 2 * k])))
                    m.num_batches_tracked.add_(1)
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
            stats = [t for m in layers for t in (m.running_mean.clone().float(), m.running_var.clone().float())]
            momenta = torch.full((len(layers),), 0.1)
            shapes = [(-1, 3, size, size), (len(layers),), *[tuple(t.shape) for t in stats]]
            with wrapper.installed():
                return ov.convert_model(wrapper, example_input=(example, momenta, *stats), input=shapes)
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
    """``(x, momenta, mean_0, var_0, mean_1, ...) -> (features, new_mean_0, new_var_0, ...)``.

    While ``installed()``, every EMA-BN layer of the encoder is swapped for a ``_TracedEmaBN``
    that takes its statistics and momentum from this call's inputs instead of its buffers and
    hands the updated statistics back, computing exactly what ``EmaBatchNorm2d.forward`` does:
    the biased batch variance and mean over (N, H, W), the EMA update, then normalisation with
    the updated statistics.
    """

    def __init__(self, encoder: torch.nn.Module, layers: list) -> None:
        super().__init__()
        self.encoder = encoder
        self.layers = layers
        self.io: dict[str, Any] = {}

    @contextmanager
    def installed(self) -> Iterator[None]:
        ids = {id(m): k for k, m in enumerate(self.layers)}
        slots = [(parent, name, child) for parent in self.encoder.modules()
                 for name, child in parent.named_children() if id(child) in ids]  # fmt: skip
        for parent, name, child in slots:
            setattr(parent, name, _TracedEmaBN(child, ids[id(child)], self.io))
        try:
            yield
        finally:
            for parent, name, child in slots:
                setattr(parent, name, child)

    def forward(self, x: torch.Tensor, momenta: torch.Tensor, *stats: torch.Tensor) -> tuple[torch.Tensor, ...]:
        self.io.update(momenta=momenta, stats=stats, out={})
        y = self.encoder.torch_forward(x)
        out = self.io["out"]
        return (y, *[t for k in range(len(self.layers)) for t in out[k]])


class _TracedEmaBN(torch.nn.Module):
    """One EMA-BN layer during functional export (see ``_FunctionalEmaForward``)."""

    def __init__(self, layer: torch.nn.Module, index: int, io: dict[str, Any]) -> None:
        super().__init__()
        self.layer, self.index, self.io = layer, index, io

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Every per-channel quantity stays (1, C, 1, 1): reductions with keepdim and broadcasts of
        # that shape keep OpenVINO's CPU plugin in its blocked layout (flat (C,) vectors cost
        # layout reorders around every layer: 1.7x slower in bf16, measured). Two-pass variance
        # (var_mean), as torch computes it: E[x^2] - E[x]^2 would be faster but can cancel.
        k, layer = self.index, self.layer
        m = self.io["momenta"][k].reshape(1, 1, 1, 1)
        mean0 = self.io["stats"][2 * k].reshape(1, -1, 1, 1)
        var0 = self.io["stats"][2 * k + 1].reshape(1, -1, 1, 1)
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
        encoder._backend = fwd
        encoder._backend_info = {
            "backend": "openvino",
            "precision": precision,
            "reason": why,
            "fingerprint": fwd.fingerprint,
            "converted_now": fwd.converted,
            "ema_bn_layers": len(fwd.layers),
        }
    else:
        encoder._backend_info = {"backend": "torch", "reason": why}
    return encoder


def refresh_backend(encoder: Any) -> Any:
    """Convert again after the encoder's weights or BN layout changed (an adapter, EMA-BN
    conversion), at the installed backend's precision; a no-op when torch runs."""
    if getattr(encoder, "_backend", None) is not None:
        accelerate(encoder, "openvino", encoder.backend_info()["precision"])
    return encoder
