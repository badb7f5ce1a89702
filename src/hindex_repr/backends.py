"""Inference backends for encoders: torch (reference) or OpenVINO (fast CPU inference).

``load_encoder(name, backend="openvino")`` (or ``accelerate(encoder, "openvino")``) converts
the encoder's forward pass (preprocessed input -> features) into an OpenVINO model, compiles it
for the CPU and routes ``encoder(x)`` through it whenever no gradient is needed. Converted
models are cached under ``$HINDEX_HOME/openvino/<fingerprint>/``; the fingerprint is the
sha256 of the encoder's full state (weights, adapter, BN statistics), its input size and the
OpenVINO version, so a change to any of them converts again and a cached model can never
serve other weights.

What the backend cannot do, it refuses, loudly, and torch runs instead:

- BatchNorm statistics that change (EMA-BN with momentum > 0): ``convert_to_ema_bn`` detaches
  the backend and says so; EMA-BN runs in torch;
- gradients (``torch.is_grad_enabled()`` inside ``forward``): torch.

``backend="auto"`` picks OpenVINO on CPU when the ``openvino`` extra is installed, else torch;
``encoder.backend_info()`` says which runs and why (it is recorded in run configs).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from .errors import ConfigError
from .io import hindex_home, tensors_digest

Backend = Literal["torch", "openvino", "auto"]
Precision = Literal["fp32", "bf16"]
BACKENDS = ("torch", "openvino", "auto")


def openvino_available() -> bool:
    """Whether the ``openvino`` extra is importable."""
    try:
        import openvino  # noqa: F401
    except ImportError:
        return False
    return True


def fingerprint(encoder: torch.nn.Module, precision: Precision) -> str:
    """Identity of a converted model: the encoder's state, input size, precision, OpenVINO version."""
    import openvino

    h = hashlib.sha256()
    h.update(tensors_digest(encoder.state_dict()).encode())
    h.update(f"|{type(encoder).__name__}|{encoder.cfg.name}|{encoder.input_size}|{precision}|".encode())
    h.update(openvino.__version__.encode())
    return h.hexdigest()


class OpenVINOForward:
    """A compiled OpenVINO model of ``encoder.forward`` (preprocessed NCHW float32 -> features)."""

    def __init__(self, encoder: torch.nn.Module, precision: Precision = "fp32", *, cache: Path | None = None) -> None:
        import openvino as ov

        if precision not in ("fp32", "bf16"):
            raise ConfigError(f"precision must be 'fp32' or 'bf16', not {precision!r}")
        self.precision = precision
        self.fingerprint = fingerprint(encoder, precision)
        folder = (cache or hindex_home() / "openvino") / self.fingerprint
        xml = folder / "model.xml"
        core = ov.Core()
        self.converted = not xml.is_file()
        if self.converted:
            size = encoder.input_size
            example = torch.zeros(1, 3, size, size)
            was_training = encoder.training
            encoder.eval()
            with torch.no_grad():
                model = ov.convert_model(_TorchForward(encoder), example_input=example, input=[(-1, 3, size, size)])
            encoder.train(was_training)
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
        out = self.compiled(arr)[0]
        return torch.from_numpy(np.asarray(out, np.float32))


class _TorchForward(torch.nn.Module):
    """The encoder's torch forward pass, detached from any installed backend (what is converted)."""

    def __init__(self, encoder: torch.nn.Module) -> None:
        super().__init__()
        self.encoder = encoder

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder.torch_forward(x)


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
        from .adapters.ema_bn import EmaBatchNorm2d

        if any(isinstance(m, EmaBatchNorm2d) and m.ema_momentum > 0 for m in encoder.modules()):
            warnings.warn(
                f"{encoder.name}: EMA-BN statistics change every batch; the openvino backend would serve stale "
                "ones, so torch runs this encoder",
                stacklevel=2,
            )
            encoder._backend_info = {"backend": "torch", "reason": "EMA-BN (momentum > 0) runs in torch"}
            return encoder
        fwd = OpenVINOForward(encoder, precision)
        encoder._backend = fwd
        encoder._backend_info = {
            "backend": "openvino",
            "precision": precision,
            "reason": why,
            "fingerprint": fwd.fingerprint,
            "converted_now": fwd.converted,
        }
    else:
        encoder._backend_info = {"backend": "torch", "reason": why}
    return encoder
