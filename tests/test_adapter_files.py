"""Adapter files: round-trip, size, base checks, corruption, composition, hub layout, diffs."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil

import pytest
import torch
from torch import nn

from hindex_repr import (
    AdapterMismatchError,
    CheckpointLayoutError,
    Source,
    WeightsNotFoundError,
    load_encoder,
    registry,
)
from hindex_repr.adapters import adapter_from_checkpoint, load_adapter, read_adapter, save_adapter
from hindex_repr.cli import main

from .upstream_layouts import write_hindex


def perturb_bn(module: nn.Module, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.add_(0.1 * torch.randn(m.weight.shape, generator=g))
                m.bias.add_(0.1 * torch.randn(m.bias.shape, generator=g))


def test_roundtrip_size_and_metadata(tmp_path, upstream_files) -> None:
    base_path, _ = upstream_files["frankmocap_hand"]
    enc = load_encoder("frankmocap_hand", weights=base_path)
    perturb_bn(enc.trunk)
    path = save_adapter(enc, tmp_path / "door.safetensors", task="door", metadata={"iters": 10})
    assert path.stat().st_size < 500_000
    _, meta = read_adapter(path)
    assert meta["hindex.base"] == "frankmocap_hand" and meta["hindex.task"] == "door"
    assert meta["hindex.base_sha256"] == enc.weights_sha256 and meta["hindex.bn_layers"] == "53"

    fresh = load_encoder("frankmocap_hand", weights=base_path)
    load_adapter(fresh, path)
    for (k, a), b in zip(enc.trunk.state_dict().items(), fresh.trunk.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert fresh.adapter_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def test_base_mismatch_and_random_base_are_refused(tmp_path, upstream_files) -> None:
    enc = load_encoder("frankmocap_hand", weights=upstream_files["frankmocap_hand"][0])
    path = save_adapter(enc, tmp_path / "a.safetensors")
    other = load_encoder("frankmocap_hand", weights=upstream_files["frankmocap_hand"][0])
    other.weights_sha256 = "0" * 64  # same architecture, different base weights
    with pytest.raises(AdapterMismatchError, match="sha256"):
        load_adapter(other, path)
    with pytest.raises(AdapterMismatchError, match="random"):
        load_adapter(load_encoder("frankmocap_hand", weights=None), path)
    with pytest.raises(AdapterMismatchError, match="base encoder"):
        load_adapter(load_encoder("rrl", weights=upstream_files["rrl"][0]), path)


def test_corrupted_and_foreign_files_are_refused(tmp_path, upstream_files) -> None:
    enc = load_encoder("frankmocap_hand", weights=upstream_files["frankmocap_hand"][0])
    path = save_adapter(enc, tmp_path / "a.safetensors")
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(path.read_bytes()[:-5000])
    with pytest.raises(CheckpointLayoutError, match="corrupted"):
        load_adapter(enc, cut)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 100)
    with pytest.raises(CheckpointLayoutError, match="not a safetensors"):
        load_adapter(enc, junk)
    conv = tmp_path / "enc.safetensors"
    assert main(["convert", "frankmocap_hand", str(upstream_files["frankmocap_hand"][0]), str(conv)]) == 0
    with pytest.raises(CheckpointLayoutError, match="not a hindex adapter"):
        load_adapter(enc, conv)


def _cache_official_frankmocap(monkeypatch, upstream_files):
    path, _ = upstream_files["frankmocap_hand"]
    entry = registry.get_entry("frankmocap_hand")
    src = Source(
        "url",
        "https://example.invalid/pose_shape_best.pth",
        sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
    )
    cfg = dataclasses.replace(entry.cfg, sources=(src,))
    monkeypatch.setitem(registry._REGISTRY, "frankmocap_hand", dataclasses.replace(entry, cfg=cfg))
    from hindex_repr.weights import download_path

    raw = download_path(cfg, src)
    raw.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(path, raw)


def test_hindex_composes_base_and_adapter(tmp_path, monkeypatch, upstream_files, isolated_home):
    _cache_official_frankmocap(monkeypatch, upstream_files)
    base = load_encoder("frankmocap_hand")
    perturb_bn(base.trunk, seed=3)
    save_adapter(base, isolated_home / "adapters" / "hindex" / "door.safetensors", task="door")
    save_adapter(base, tmp_path / "repo", task="door")  # hub-repo folder layout
    assert (tmp_path / "repo" / "README.md").read_text().count("door") >= 1

    by_task = load_encoder("hindex", task="door")
    by_path = load_encoder("hindex", adapter=tmp_path / "repo")
    calls = []

    def fake_download(**kw):
        calls.append(kw)
        return str(tmp_path / "repo" / "adapter.safetensors")

    import huggingface_hub

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", fake_download)
    by_hub = load_encoder("hindex", adapter="someone/hindex-door")
    assert calls[0]["repo_id"] == "someone/hindex-door"
    for enc in (by_task, by_path, by_hub):
        assert enc.name == "hindex" and enc.adapter
        for a, b in zip(enc.trunk.state_dict().values(), base.trunk.state_dict().values(), strict=True):
            assert torch.equal(a, b)
    assert "adapter=" in repr(by_hub)


def test_task_without_weights_explains_options(isolated_home) -> None:
    with pytest.raises(WeightsNotFoundError) as err:
        load_encoder("hindex", task="pen")
    msg = str(err.value)
    assert "pen.safetensors" in msg and "pen.pth" in msg and "adapter-from-checkpoint" in msg


def test_released_checkpoint_by_task(isolated_home, upstream_files) -> None:
    src, sd = upstream_files["hindex"]
    dst = isolated_home / "downloads" / "hindex" / "hammer-v0.pth"
    dst.parent.mkdir(parents=True)
    shutil.copy(src, dst)
    enc = load_encoder("hindex", task="hammer")
    assert torch.equal(enc.trunk.layer2[1].bn3.weight, sd["layer2.1.bn3.weight"])


def test_adapter_from_checkpoint_reports_only_bn_affine(tmp_path, upstream_files) -> None:
    base_path, base_sd = upstream_files["frankmocap_hand"]
    adapted = {k: v.clone() for k, v in base_sd.items()}
    for k in adapted:
        if ("bn" in k or "downsample.1" in k) and k.endswith(("weight", "bias")):
            adapted[k] += 0.01
    stage2 = tmp_path / "door.pth"
    write_hindex(stage2, base=adapted)
    out, diff = adapter_from_checkpoint(base_path, stage2, tmp_path / "door.safetensors", task="door")
    assert diff.only_bn_affine_params_changed and not diff.running_stats_changed
    assert len(diff.changed["bn_weight"]) == len(diff.changed["bn_bias"]) == 53
    assert diff.changed_parameters == 53_120 and diff.total_parameters == 23_508_032
    enc = load_encoder("frankmocap_hand", weights=base_path)
    load_adapter(enc, out)
    for k, v in enc.trunk.state_dict().items():
        if not k.endswith("num_batches_tracked"):
            assert torch.equal(v, adapted[k]), k

    adapted["layer4.0.conv2.weight"] += 1e-3  # now the claim fails, and is reported
    write_hindex(stage2, base=adapted)
    rc = main(["adapter-from-checkpoint", str(base_path), str(stage2), str(tmp_path / "x.safetensors"), "--strict"])
    assert rc == 3
    _, diff = adapter_from_checkpoint(base_path, stage2, tmp_path / "y.safetensors")
    assert diff.changed["conv_or_other"] == ["layer4.0.conv2.weight"]
    assert "NON-BN" in diff.summary()
