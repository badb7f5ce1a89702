"""EMA BatchNorm: hand-computed updates, m = 0 identity, scopes, pausing, reverting."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import nn

from hindex_repr import load_encoder
from hindex_repr.adapters import (
    EmaBatchNorm2d,
    convert_to_ema_bn,
    ema_bn_layers,
    ema_bn_paused,
    revert_ema_bn,
)


def two_bn_net(seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    net = nn.Sequential(nn.BatchNorm2d(3), nn.Sequential(nn.ReLU(), nn.BatchNorm2d(3)))
    for bn in (net[0], net[1][1]):
        bn.running_mean.uniform_(-0.5, 0.5)
        bn.running_var.uniform_(0.5, 2.0)
        bn.weight.data.uniform_(0.5, 1.5)
        bn.bias.data.uniform_(-0.5, 0.5)
    return net.eval()


def np_bn(x, rm, rv, w, b, eps=1e-5):
    return (x - rm[None, :, None, None]) / np.sqrt(rv[None, :, None, None] + eps) * w[None, :, None, None] + b[
        None, :, None, None
    ]


def test_ema_updates_match_numpy_over_several_batches() -> None:
    m = 0.1
    net = two_bn_net()
    params = [
        {k: getattr(bn, k).detach().double().numpy().copy() for k in ("running_mean", "running_var", "weight", "bias")}
        for bn in (net[0], net[1][1])
    ]
    convert_to_ema_bn(net, m)
    rng = np.random.default_rng(0)
    for step in range(4):
        net.train(step % 2 == 1)  # updates happen in train and eval mode alike
        x = rng.normal(1.0, 2.0, (5, 3, 4, 6))
        h = x
        for i, p in enumerate(params):
            if i == 1:
                h = np.maximum(h, 0)
            p["running_mean"] = (1 - m) * p["running_mean"] + m * h.mean((0, 2, 3))
            p["running_var"] = (1 - m) * p["running_var"] + m * h.var((0, 2, 3))  # biased
            h = np_bn(h, p["running_mean"], p["running_var"], p["weight"], p["bias"])
        with torch.no_grad():
            out = net(torch.from_numpy(x).float())
        np.testing.assert_allclose(out.numpy(), h, rtol=1e-4, atol=1e-4)
        for bn, p in zip((net[0], net[1][1]), params, strict=True):
            np.testing.assert_allclose(bn.running_mean.numpy(), p["running_mean"], rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(bn.running_var.numpy(), p["running_var"], rtol=1e-5, atol=1e-6)


def test_momentum_zero_is_bit_identical_to_frozen_bn(upstream_files) -> None:
    enc = load_encoder("rrl", weights=upstream_files["rrl"][0])
    frozen = copy.deepcopy(enc)
    convert_to_ema_bn(enc, 0.0)
    stats_before = {k: v.clone() for k, v in enc.trunk.state_dict().items()}
    x = torch.rand(3, 3, 96, 96)
    with torch.no_grad():
        assert torch.equal(enc(x), frozen(x))
    assert all(torch.equal(stats_before[k], v) for k, v in enc.trunk.state_dict().items())


def test_scopes_all_and_stem() -> None:
    enc = convert_to_ema_bn(load_encoder("frankmocap_hand", weights=None), 0.01)
    assert len(ema_bn_layers(enc)) == 53
    assert not [m for m in enc.trunk.modules() if isinstance(m, nn.BatchNorm2d) and not isinstance(m, EmaBatchNorm2d)]
    stem = convert_to_ema_bn(load_encoder("frankmocap_hand", weights=None), 0.01, scope="stem")
    assert len(ema_bn_layers(stem)) == 1
    assert isinstance(stem.trunk.bn1, EmaBatchNorm2d)
    assert not isinstance(stem.trunk.layer1[0].bn1, EmaBatchNorm2d)


def test_pause_revert_and_state_dict_roundtrip() -> None:
    enc = convert_to_ema_bn(load_encoder("rrl", weights=None), 0.5)
    frames = torch.randint(0, 256, (2, 64, 64, 3), dtype=torch.uint8)
    before = enc.trunk.bn1.running_mean.clone()
    enc.encode(frames)  # under torch.inference_mode
    assert not torch.equal(before, enc.trunk.bn1.running_mean)
    moved = enc.trunk.bn1.running_mean.clone()
    with ema_bn_paused(enc):
        paused_out = enc.encode(frames)
        assert torch.equal(moved, enc.trunk.bn1.running_mean)
    assert not enc.trunk.bn1.paused
    sd = enc.trunk.state_dict()
    fresh = load_encoder("rrl", weights=None)
    fresh.trunk.load_state_dict(sd, strict=True)
    revert_ema_bn(enc)
    assert not ema_bn_layers(enc)
    assert all(type(m) is nn.BatchNorm2d for m in enc.trunk.modules() if isinstance(m, nn.BatchNorm2d))
    torch.testing.assert_close(enc.encode(frames), paused_out, rtol=0, atol=0)
    torch.testing.assert_close(fresh.encode(frames), paused_out, rtol=0, atol=0)


def test_batch_of_one_stays_finite() -> None:
    net = convert_to_ema_bn(two_bn_net(), 0.3)
    with torch.no_grad():
        out = net(torch.rand(1, 3, 1, 1))
    assert torch.isfinite(out).all()
    assert torch.isfinite(net[0].running_var).all()


def test_vit_and_bad_momentum_are_rejected() -> None:
    vit = load_encoder("mvp", weights=None)
    with pytest.raises(ValueError, match="allow_empty"):
        convert_to_ema_bn(vit, 0.1)
    assert convert_to_ema_bn(vit, 0.1, allow_empty=True) is vit
    for bad in (-0.1, 1.5, "0.1"):
        with pytest.raises(ValueError, match=r"\[0, 1\]"):
            convert_to_ema_bn(two_bn_net(), bad)
    with pytest.raises(ValueError, match="scope"):
        convert_to_ema_bn(two_bn_net(), 0.1, scope="layer4")
