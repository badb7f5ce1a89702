"""Inference backends for encoders: torch (reference), OpenVINO (fast CPU inference) or inductor.

``load_encoder(name, backend="openvino")`` (or ``accelerate(encoder, "openvino")``) converts
the encoder's forward pass (preprocessed input -> features) into an OpenVINO model, compiles it
for the CPU and routes ``encoder(x)`` through it whenever no gradient is needed. Converted
models are cached under ``$HINDEX_HOME/openvino/<fingerprint>/``; the fingerprint is the
sha256 of the encoder's state (weights, adapter, frozen BN statistics), its input size, its
EMA-BN layout and the OpenVINO version, so a change to any of them converts again and a
cached model can never serve other weights.

EMA BatchNorm (H-InDex stage 3) runs on the fast path too, exactly: an encoder with
``EmaBatchNorm2d`` layers is exported *functionally* (``hindex_repr.ema_export``): the frames,
every EMA layer's momentum (0 while paused) and running statistics go in; the features and the
updated statistics come out and are written back into the torch buffers after each batch. So
checkpoints, pausing, ``adaptive_state_dict`` and a later switch to torch all see the same
statistics, and fp32 features and statistics equal the torch EMA path to 1e-5
(``tests/test_backends.py``, ``tests/test_inductor.py``).

What the backend cannot do, torch does: passes that need gradients
(``torch.is_grad_enabled()`` inside ``forward``) and non-float32 inputs run in torch.

``backend="inductor"`` compiles the same functional form with ``torch.compile``
(``hindex_repr.inductor``): the fast path for EMA-BN on every layer, whose per-layer
statistics and normalisation inductor fuses into two kernels.

``backend="auto"`` picks OpenVINO on CPU when the ``openvino`` extra is installed, else torch;
``encoder.backend_info()`` says which runs and why (it is recorded in run configs).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from .adapters.ema_bn import EmaBatchNorm2d
from .ema_export import FunctionalEmaForward, TorchForward, ema_layers, pack_state, write_back
from .errors import ConfigError
from .io import hindex_home
from .tensors import tensors_digest

Backend = Literal["torch", "openvino", "inductor", "auto"]
Precision = Literal["fp32", "bf16"]
BACKENDS = ("torch", "openvino", "inductor", "auto")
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
        self.layers = ema_layers(encoder)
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
        momenta, state = pack_state(self.layers)
        out = self.compiled([arr, state.numpy()])
        if any(momenta):
            write_back(self.layers, momenta, torch.from_numpy(np.asarray(out[1])))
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
                return ov.convert_model(TorchForward(encoder), example_input=example, input=[(-1, 3, size, size)])
            wrapper = FunctionalEmaForward(encoder, layers)
            state = pack_state(layers)[1]
            with wrapper.installed():
                return ov.convert_model(wrapper, example_input=(example, state), input=[(-1, 3, size, size),
                                                                                       tuple(state.shape)])  # fmt: skip
    finally:
        encoder.train(was_training)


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
    if backend == "inductor":
        from .inductor import inductor_unavailable

        why = inductor_unavailable(dev)
        if why:
            raise ConfigError(why)
        return "inductor", "requested"
    if dev == "cpu" and openvino_available():
        return "openvino", "auto: CPU with openvino installed"
    return "torch", "auto: " + ("openvino is not installed" if dev == "cpu" else f"device {dev}")


def accelerate(encoder: Any, backend: Backend = "openvino", precision: Precision = "fp32") -> Any:
    """Route ``encoder``'s no-grad forward passes through ``backend`` (in place); returns it."""
    chosen, why = resolve_backend(backend, encoder.device)
    encoder.detach_backend()
    if chosen == "torch":
        encoder.set_backend(None, {"backend": "torch", "reason": why})
        return encoder
    if chosen == "openvino":
        fwd: Any = OpenVINOForward(encoder, precision)
        extra = {"fingerprint": fwd.fingerprint, "converted_now": fwd.converted}
    else:
        from .inductor import InductorForward

        fwd, extra = InductorForward(encoder, precision), {}
    info = {"backend": chosen, "precision": precision, "reason": why, **extra, "ema_bn_layers": len(fwd.layers)}
    encoder.set_backend(fwd, info)
    return encoder


def refresh_backend(encoder: Any) -> Any:
    """``encoder.refresh_backend()`` for any module (a no-op for one without a backend)."""
    if hasattr(encoder, "refresh_backend"):
        encoder.refresh_backend()
    return encoder
