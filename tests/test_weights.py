"""Resolution of official weights: cache, hub, URL, checksums, offline errors and safe loading."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import http.server
import os
import shutil
import threading
from pathlib import Path

import pytest
import torch

from hindex_repr import (
    CheckpointLayoutError,
    ChecksumError,
    DataError,
    Source,
    UnsafeCheckpointError,
    WeightsNotFoundError,
    load_encoder,
    registry,
)
from hindex_repr.io import file_digest, is_safetensors
from hindex_repr.tensors import read_safetensors
from hindex_repr.weights import converted_path, download_path


def with_sources(monkeypatch, name: str, *sources: Source):
    """Swap an encoder's official sources (the real ones need the network)."""
    entry = registry.get_entry(name)
    cfg = dataclasses.replace(entry.cfg, sources=tuple(sources))
    monkeypatch.setitem(registry._REGISTRY, name, dataclasses.replace(entry, cfg=cfg))
    return cfg


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_official_from_download_cache_converts_once(monkeypatch, upstream_files) -> None:
    path, sd = upstream_files["rrl"]
    cfg = with_sources(
        monkeypatch, "rrl", Source("url", "https://example.invalid/" + path.name, sha256=sha256(path)[:8])
    )
    raw = download_path(cfg, cfg.sources[0])
    raw.parent.mkdir(parents=True)
    shutil.copy(path, raw)
    enc = load_encoder("rrl")
    assert enc.pretrained and enc.weights_sha256 == sha256(path)
    conv = converted_path(cfg)
    assert is_safetensors(conv)
    _, meta = read_safetensors(conv)
    assert meta["hindex.encoder"] == "rrl" and meta["hindex.source_sha256"] == sha256(path)
    raw.unlink()  # the converted copy alone must now suffice
    again = load_encoder("rrl")
    assert again.weights_sha256 == enc.weights_sha256
    assert torch.equal(again.trunk.layer3[2].bn2.running_var, sd["layer3.2.bn2.running_var"])


def test_checksum_mismatch_is_refused_and_not_cached(monkeypatch, upstream_files) -> None:
    path, _ = upstream_files["mvp"]
    cfg = with_sources(
        monkeypatch, "mvp", Source("url", "https://example.invalid/m.pth", filename="m.pth", md5="0" * 32)
    )
    raw = download_path(cfg, cfg.sources[0])
    raw.parent.mkdir(parents=True)
    shutil.copy(path, raw)
    with pytest.raises(ChecksumError) as err:
        load_encoder("mvp")
    assert "0" * 32 in str(err.value) and file_digest(path, "md5") in str(err.value)
    assert not converted_path(cfg).exists()


def test_offline_without_cache_names_file_sources_and_destination(monkeypatch, isolated_home):
    with pytest.raises(WeightsNotFoundError) as err:
        load_encoder("vc1")
    msg = str(err.value)
    assert "facebook/vc1-base" in msg and "vc1_vitb.pth" in msg
    assert str(isolated_home / "downloads" / "vc1" / "pytorch_model.bin") in msg
    assert "weights=" in msg
    assert not (isolated_home / "encoders").exists()


class _Server:
    def __init__(self, root: Path):
        handler = functools.partial(_QuietHandler, directory=str(root))
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> str:
        self.thread.start()
        return f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


def test_url_download_verifies_then_caches(monkeypatch, upstream_files) -> None:
    monkeypatch.delenv("HINDEX_OFFLINE")
    monkeypatch.delenv("HF_HUB_OFFLINE")
    path, sd = upstream_files["frankmocap_hand"]
    with _Server(path.parent) as base:
        cfg = with_sources(monkeypatch, "frankmocap_hand", Source("url", f"{base}/{path.name}", sha256=sha256(path)))
        enc = load_encoder("frankmocap_hand")
    raw = download_path(cfg, cfg.sources[0])
    assert raw.read_bytes() == path.read_bytes()
    assert not [p for p in raw.parent.iterdir() if p.name.endswith(".part")]
    assert torch.equal(enc.trunk.conv1.weight, sd["conv1.weight"])


def test_url_download_with_bad_checksum_leaves_nothing(monkeypatch, upstream_files) -> None:
    monkeypatch.delenv("HINDEX_OFFLINE")
    monkeypatch.delenv("HF_HUB_OFFLINE")
    path, _ = upstream_files["frankmocap_hand"]
    with _Server(path.parent) as base:
        cfg = with_sources(monkeypatch, "frankmocap_hand", Source("url", f"{base}/{path.name}", sha256="f" * 64))
        with pytest.raises(ChecksumError, match="f" * 64):
            load_encoder("frankmocap_hand")
    folder = download_path(cfg, cfg.sources[0]).parent
    assert list(folder.iterdir()) == []
    assert not converted_path(cfg).exists()


def test_unreachable_url_falls_through_to_a_clear_error(monkeypatch) -> None:
    monkeypatch.delenv("HINDEX_OFFLINE")
    monkeypatch.delenv("HF_HUB_OFFLINE")
    with_sources(monkeypatch, "rrl", Source("url", "http://127.0.0.1:9/none.pth"))
    with pytest.raises(WeightsNotFoundError, match=r"127\.0\.0\.1:9"):
        load_encoder("rrl")


def test_hub_source_uses_hf_hub_download(monkeypatch, upstream_files) -> None:
    path, sd = upstream_files["r3m"]
    calls = []

    def fake_download(**kwargs):
        calls.append(kwargs)
        return str(path)

    import huggingface_hub

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", fake_download)
    with_sources(monkeypatch, "r3m", Source("hub", "someone/r3m", filename="pytorch_model.bin", sha256=sha256(path)))
    enc = load_encoder("r3m")
    assert calls == [
        {
            "repo_id": "someone/r3m",
            "filename": "pytorch_model.bin",
            "revision": None,
            "local_files_only": True,
        }
    ]
    assert torch.equal(enc.trunk.conv1.weight, sd["conv1.weight"])


class _Evil:
    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_pickle_that_runs_code_is_refused(tmp_path) -> None:
    marker = tmp_path / "pwned"
    torch.save({"model": _Evil(marker)}, tmp_path / "evil.pth")
    with pytest.raises(UnsafeCheckpointError, match="weights_only"):
        load_encoder("mvp", weights=tmp_path / "evil.pth")
    assert not marker.exists()


def test_truncated_checkpoint_is_an_error(tmp_path, upstream_files) -> None:
    path, _ = upstream_files["rrl"]
    cut = tmp_path / "cut.pth"
    cut.write_bytes(path.read_bytes()[: 1 << 20])
    with pytest.raises(DataError, match="truncated"):
        load_encoder("rrl", weights=cut)


def test_converted_safetensors_roundtrip_and_name_check(tmp_path, upstream_files) -> None:
    from hindex_repr.cli import main

    src, sd = upstream_files["vc1"]
    dst = tmp_path / "vc1.safetensors"
    assert main(["convert", "vc1", str(src), str(dst)]) == 0
    enc = load_encoder("vc1", weights=dst)
    assert enc.weights_sha256 == sha256(src)  # identity follows the upstream file
    assert torch.equal(enc.trunk.blocks[5].mlp.fc1.weight, sd["blocks.5.mlp.fc1.weight"])
    with pytest.raises(CheckpointLayoutError, match="'vc1'"):
        load_encoder("mvp", weights=dst)


def test_missing_path_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(WeightsNotFoundError, match="does not exist"):
        load_encoder("rrl", weights=tmp_path / "nope.pth")
