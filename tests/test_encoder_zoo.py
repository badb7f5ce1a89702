"""Each zoo encoder loads its upstream layout strictly and computes what upstream computes."""

from __future__ import annotations

import pytest
import timm
import torch
import torchvision
from torch import nn

from hindex_repr import (
    CheckpointLayoutError,
    UnknownEncoderError,
    WeightsNotFoundError,
    list_encoders,
    load_encoder,
)

from .upstream_layouts import write_r3m, write_vc1

RESNETS = ["rrl", "r3m", "frankmocap_hand", "hindex"]
VITS = {"vc1": (768, 12), "mvp": (384, 12)}


def test_list_has_the_paper_encoders() -> None:
    assert {"hindex", "frankmocap_hand", "vc1", "mvp", "r3m", "rrl"} <= set(list_encoders())


def reference_resnet(sd: dict) -> nn.Module:
    ref = torchvision.models.resnet50(weights=None)
    ref.fc = nn.Identity()
    ref.load_state_dict(sd, strict=True)
    return ref.eval()


@pytest.mark.parametrize("name", RESNETS)
def test_resnet_family_matches_torchvision_reference(name, upstream_files) -> None:
    path, sd = upstream_files[name]
    enc = load_encoder(name, weights=path)
    assert enc.pretrained and not enc.training
    assert enc.feature_dim == 2048 and enc.input_size == 224
    # every trunk tensor is the one from the file
    for key, value in enc.trunk.state_dict().items():
        if not key.endswith("num_batches_tracked"):
            assert torch.equal(value, sd[key]), key
    x = torch.rand(2, 3, 224, 224)
    ref = reference_resnet(sd)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), ref(x), rtol=0, atol=0)
        spatial = enc.forward_spatial(x)
    assert spatial.shape == (2, 2048, 7, 7)
    torch.testing.assert_close(spatial.mean((2, 3)), enc(x), rtol=1e-6, atol=1e-6)


def test_rrl34_matches_torchvision_resnet34(upstream_files) -> None:
    path, sd = upstream_files["rrl34"]
    enc = load_encoder("rrl34", weights=path)
    assert enc.pretrained and enc.feature_dim == 512
    ref = torchvision.models.resnet34(weights=None)
    ref.fc = nn.Identity()
    ref.load_state_dict(sd, strict=True)
    x = torch.rand(2, 3, 224, 224)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), ref.eval()(x), rtol=0, atol=0)
        assert enc.forward_spatial(x).shape == (2, 512, 7, 7)


def mae_reference_features(net: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """The upstream (VC-1 / MVP) forward: pos-embed, cls token, blocks, norm, class token."""
    tokens = net.patch_embed(x) + net.pos_embed[:, 1:, :]
    cls = (net.cls_token + net.pos_embed[:, :1, :]).expand(x.shape[0], -1, -1)
    h = torch.cat([cls, tokens], dim=1)
    for blk in net.blocks:
        h = blk(h)
    return net.norm(h)[:, 0]


@pytest.mark.parametrize("name", list(VITS))
def test_vit_family_matches_mae_reference(name, upstream_files) -> None:
    path, sd = upstream_files[name]
    dim, heads = VITS[name]
    enc = load_encoder(name, weights=path)
    assert enc.feature_dim == dim
    assert all(b.attn.num_heads == heads for b in enc.trunk.blocks)
    ref = timm.models.vision_transformer.VisionTransformer(
        patch_size=16, embed_dim=dim, depth=12, num_heads=heads, num_classes=0
    ).eval()
    ref.load_state_dict(sd, strict=True)
    x = torch.rand(2, 3, 224, 224)
    with torch.no_grad():
        torch.testing.assert_close(enc(x), mae_reference_features(ref, x), rtol=1e-5, atol=1e-5)


def test_mvp_head_count_changes_the_function(upstream_files) -> None:
    """Same tensors, 6 heads (timm's vit_small default) -> different features: 12 matters."""
    path, sd = upstream_files["mvp"]
    enc = load_encoder("mvp", weights=path)
    six = timm.create_model("vit_small_patch16_224", pretrained=False, num_classes=0).eval()
    six.load_state_dict(sd, strict=True)  # a strict load does not catch the wrong head count
    x = torch.rand(1, 3, 224, 224)
    with torch.no_grad():
        assert (enc(x) - six(x)).abs().max() > 1e-3


@pytest.mark.integration
def test_r3m_hub_layout_and_vc1_unwrapped_and_args(tmp_path) -> None:
    sd = write_r3m(tmp_path / "pytorch_model.bin", seed=11, hub_layout=True)
    enc = load_encoder("r3m", weights=tmp_path / "pytorch_model.bin")
    assert torch.equal(enc.trunk.conv1.weight, sd["conv1.weight"])
    for kwargs in ({"wrapped": False}, {"with_args": True}):
        p = tmp_path / f"vc1_{len(kwargs)}_{next(iter(kwargs))}.pth"
        sd = write_vc1(p, seed=12, **kwargs)
        enc = load_encoder("vc1", weights=p)
        assert torch.equal(enc.trunk.pos_embed, sd["pos_embed"])


def test_strict_load_reports_missing_and_unexpected(tmp_path, upstream_files) -> None:
    _, sd = upstream_files["mvp"]
    broken = {k: v for k, v in sd.items() if k != "blocks.3.attn.qkv.weight"}
    broken["head.weight"] = torch.zeros(10, 384)
    torch.save({"model": broken}, tmp_path / "broken.pth")
    with pytest.raises(CheckpointLayoutError) as err:
        load_encoder("mvp", weights=tmp_path / "broken.pth")
    assert "blocks.3.attn.qkv.weight" in str(err.value) and "head.weight" in str(err.value)


def test_wrong_family_file_is_rejected(upstream_files) -> None:
    with pytest.raises(CheckpointLayoutError, match="unexpected keys"):
        load_encoder("rrl", weights=upstream_files["frankmocap_hand"][0])
    with pytest.raises(CheckpointLayoutError, match="pose_net"):
        load_encoder("hindex", weights=upstream_files["rrl"][0])


def test_random_weights_are_flagged() -> None:
    enc = load_encoder("rrl", weights=None)
    assert enc.pretrained is False and enc.weights_sha256 is None
    assert "RANDOM WEIGHTS" in repr(enc)
    assert not any(p.requires_grad for p in enc.parameters())


def test_unknown_name_suggests_close_match() -> None:
    with pytest.raises(UnknownEncoderError) as err:
        load_encoder("vc-2")
    msg = str(err.value)
    assert "'vc1'" in msg and "rrl" in msg and "frankmocap_hand" in msg


def test_hindex_without_checkpoint_says_what_it_needs() -> None:
    with pytest.raises(WeightsNotFoundError, match="per-task"):
        load_encoder("hindex")


def test_encode_chunks_equal_one_batch() -> None:
    enc = load_encoder("frankmocap_hand", weights=None)
    frames = torch.randint(0, 256, (5, 240, 320, 3), dtype=torch.uint8)
    whole = enc.encode(frames, batch_size=64)
    chunked = enc.encode(frames, batch_size=2)
    torch.testing.assert_close(whole, chunked, rtol=1e-5, atol=1e-5)
    single = enc.encode(frames[0].numpy())
    assert single.shape == (1, 2048)
    torch.testing.assert_close(single[0], whole[0], rtol=1e-5, atol=1e-5)
