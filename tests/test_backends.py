"""Inference backends: OpenVINO against the torch reference, its cache, EMA-BN and fallbacks."""

from __future__ import annotations

import pytest
import torch

from hindex_repr import load_encoder
from hindex_repr.errors import ConfigError

ov = pytest.importorskip("openvino", reason="the openvino extra is not installed")


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


@pytest.mark.parametrize("name", ["rrl", "mvp"])  # a ResNet-50 and a ViT
def test_openvino_fp32_matches_torch(name) -> None:
    enc = load_encoder(name, weights=None)
    x = enc.preprocess(
        torch.randint(0, 256, (3, 200, 200, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    )
    with torch.no_grad():
        ref = enc(x)
    from hindex_repr.backends import accelerate

    accelerate(enc, "openvino")
    assert enc.backend_info()["backend"] == "openvino"
    with torch.no_grad():
        assert _rel(enc(x), ref) < 1e-5
    y = enc(x.requires_grad_(True))  # with gradients torch runs, so backward works
    y.sum().backward()
    assert x.grad is not None


def test_converted_models_are_cached_by_the_weights_fingerprint(tmp_path) -> None:
    from hindex_repr.adapters import save_adapter
    from hindex_repr.adapters.files import load_adapter

    enc = load_encoder("rrl", weights=None, backend="openvino")
    first = enc.backend_info()
    assert first["converted_now"]
    from hindex_repr.backends import accelerate

    again = load_encoder("rrl", weights=None)
    again.load_state_dict(enc.state_dict())  # the same weights in another encoder
    info = accelerate(again, "openvino").backend_info()
    assert info["fingerprint"] == first["fingerprint"] and not info["converted_now"]  # the cached model
    # an adapter changes BN affine parameters: a new fingerprint, converted again, outputs follow
    other = load_encoder("rrl", weights=None)
    other.load_state_dict(enc.state_dict())
    with torch.no_grad():
        for m in other.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.mul_(1.5)
    save_adapter(other, tmp_path / "a.safetensors", task="door")
    load_adapter(enc, tmp_path / "a.safetensors")
    assert enc.backend_info()["backend"] == "openvino" and enc.backend_info()["fingerprint"] != first["fingerprint"]
    x = torch.rand(2, 3, 224, 224)
    with torch.no_grad():
        assert _rel(enc(x), other(x)) < 1e-5


def test_ema_bn_detaches_the_backend_and_runs_in_torch() -> None:
    from hindex_repr.adapters import convert_to_ema_bn

    enc = load_encoder("rrl", weights=None, backend="openvino")
    with pytest.warns(UserWarning, match="EMA-BN statistics change every batch"):
        convert_to_ema_bn(enc, momentum=0.1)
    assert enc.backend_info()["backend"] == "torch"
    bn = enc.trunk.bn1
    before = bn.running_mean.clone()
    with torch.no_grad():
        enc(torch.rand(4, 3, 224, 224))
    assert not torch.equal(before, bn.running_mean)  # statistics moved: torch ran EMA-BN


def test_backend_requests_that_cannot_run_say_why(monkeypatch) -> None:
    from hindex_repr import backends

    monkeypatch.setattr(backends, "openvino_available", lambda: False)
    with pytest.raises(ConfigError, match=r"pip install 'hindex-dex\[openvino\]'"):
        load_encoder("rrl", weights=None, backend="openvino")
    enc = load_encoder("rrl", weights=None, backend="auto")
    assert enc.backend_info() == {"backend": "torch", "reason": "auto: openvino is not installed"}
    with pytest.raises(ConfigError, match="backend must be one of"):
        load_encoder("rrl", weights=None, backend="tensorrt")
