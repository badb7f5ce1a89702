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
    import warnings

    from hindex_repr.backends import accelerate

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        accelerate(enc, "openvino")
    jit = [w for w in caught if "torch.jit" in str(w.message)]
    assert not jit, f"the conversion leaked {jit[0].message}"  # the user cannot act on jit's deprecation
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


@pytest.mark.integration
@pytest.mark.parametrize("scope", ["all", "stem"])
def test_ema_bn_runs_exactly_on_the_backend(scope) -> None:
    """The functional export: fp32 features and statistics equal the torch EMA path after N
    batches (1e-5), paused batches leave the statistics alone, and the model converted once
    serves every later batch (its statistics are inputs, not constants)."""
    from hindex_repr.adapters import convert_to_ema_bn, ema_bn_layers, ema_bn_paused, ema_bn_settings, revert_ema_bn
    from hindex_repr.backends import accelerate

    from .upstream_layouts import randomise_bn

    ref = load_encoder("rrl", weights=None)
    randomise_bn(ref)
    fast = load_encoder("rrl", weights=None)
    fast.load_state_dict(ref.state_dict())
    convert_to_ema_bn(ref, 0.1, scope=scope)
    accelerate(fast, "openvino")
    convert_to_ema_bn(fast, 0.1, scope=scope)  # converts again, EMA layers now functional
    info = fast.backend_info()
    assert info["backend"] == "openvino" and info["ema_bn_layers"] == (53 if scope == "all" else 1)
    start = ema_bn_layers(fast)[0].running_var.clone()
    g = torch.Generator().manual_seed(1)
    for n in (3, 1, 4, 2, 5):
        x = torch.rand(n, 3, 224, 224, generator=g)
        with torch.no_grad():
            assert _rel(fast(x), ref(x)) < 1e-5
    for a, b in zip(ema_bn_layers(ref), ema_bn_layers(fast), strict=True):
        assert _rel(b.running_mean, a.running_mean) < 1e-5 and _rel(b.running_var, a.running_var) < 1e-5
        assert int(b.num_batches_tracked) == int(a.num_batches_tracked) == 5
    moved = ema_bn_layers(fast)[0].running_var.clone()
    assert not torch.equal(moved, start)
    with ema_bn_paused(ref), ema_bn_paused(fast), torch.no_grad():  # m = 0 fed: normalise, no update
        assert _rel(fast(x), ref(x)) < 1e-5
    assert torch.equal(ema_bn_layers(fast)[0].running_var, moved)
    again = load_encoder("rrl", weights=None)
    again.load_state_dict(ref.state_dict())
    convert_to_ema_bn(again, 0.1, scope=scope)
    assert not accelerate(again, "openvino").backend_info()["converted_now"]  # other statistics, same model
    revert_ema_bn(fast)  # frozen again: constants in a plain compiled model
    assert fast.backend_info()["ema_bn_layers"] == 0
    frozen = fast.trunk.bn1.running_var.clone()
    with torch.no_grad():
        fast(x)
    assert torch.equal(fast.trunk.bn1.running_var, frozen)
    # the one call the RL side makes: EMA-BN converted before the backend compiles the encoder
    one = load_encoder("rrl", weights=None, momentum=0.1, ema_scope=scope, backend="openvino")
    assert one.backend_info()["ema_bn_layers"] == (53 if scope == "all" else 1)
    assert ema_bn_settings(one) == {"momentum": 0.1, "scope": scope} and ema_bn_settings(fast)["momentum"] == 0.0


def test_backend_requests_that_cannot_run_say_why(monkeypatch) -> None:
    from hindex_repr import backends

    monkeypatch.setattr(backends, "openvino_available", lambda: False)
    with pytest.raises(ConfigError, match=r"pip install 'hindex-dex\[openvino\]'"):
        load_encoder("rrl", weights=None, backend="openvino")
    enc = load_encoder("rrl", weights=None, backend="auto")
    assert enc.backend_info() == {"backend": "torch", "reason": "auto: openvino is not installed"}
    with pytest.raises(ConfigError, match="backend must be one of"):
        load_encoder("rrl", weights=None, backend="tensorrt")
