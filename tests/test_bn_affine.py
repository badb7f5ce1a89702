"""BN-affine-only training: the parameter budget, and that nothing else moves."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from hindex_repr import load_encoder
from hindex_repr.adapters import bn_stats_frozen, freeze_all_but_bn_affine, unfreeze_bn_stats


def test_resnet50_budget_matches_hand_count() -> None:
    enc = load_encoder("frankmocap_hand", weights=None)
    stats = freeze_all_but_bn_affine(enc)
    # independent count: 2 * channels of every BatchNorm2d in torchvision's ResNet-50
    bns = [m for m in enc.trunk.modules() if isinstance(m, nn.BatchNorm2d)]
    assert stats.bn_layers == len(bns) == 53
    assert stats.trainable == sum(2 * m.num_features for m in bns) == 53_120
    assert stats.total == 23_508_032
    assert abs(stats.fraction - 0.00226) < 5e-6
    assert "0.226%" in str(stats)
    trainable = {n for n, p in enc.trunk.named_parameters() if p.requires_grad}
    assert all(n.endswith((".weight", ".bias")) and ("bn" in n or "downsample.1" in n) for n in trainable)


def test_only_bn_affine_changes_and_stats_stay(upstream_files) -> None:
    enc = load_encoder("rrl", weights=upstream_files["rrl"][0])
    freeze_all_but_bn_affine(enc)
    enc.train()
    assert bn_stats_frozen(enc)
    assert all(not m.training for m in enc.trunk.modules() if isinstance(m, nn.BatchNorm2d))
    assert enc.trunk.layer1.training  # containers do follow train()
    before = {k: v.clone() for k, v in enc.trunk.state_dict().items()}
    opt = torch.optim.Adam([p for p in enc.parameters() if p.requires_grad], lr=1e-2)
    x = torch.rand(2, 3, 64, 64)
    for _ in range(3):
        opt.zero_grad()
        enc(x).pow(2).mean().backward()
        opt.step()
    after = enc.trunk.state_dict()
    bn_affine = {n for n, p in enc.trunk.named_parameters() if p.requires_grad}
    moved = {k for k in after if not torch.equal(before[k], after[k])}
    assert moved and moved <= bn_affine  # every other tensor bit-identical, stats included
    assert len(moved) > 50


def test_unfreeze_and_deepcopy() -> None:
    enc = load_encoder("rrl", weights=None)
    freeze_all_but_bn_affine(enc)
    clone = copy.deepcopy(enc)
    clone.train()
    assert not clone.trunk.bn1.training and bn_stats_frozen(clone)
    unfreeze_bn_stats(enc)
    enc.train()
    assert enc.trunk.bn1.training and not bn_stats_frozen(enc)
    assert not clone.trunk.bn1.training  # the copy's override is its own


def test_vit_has_no_bn_to_adapt() -> None:
    with pytest.raises(ValueError, match="LayerNorm"):
        freeze_all_but_bn_affine(load_encoder("mvp", weights=None))
