"""Shared fixtures: an isolated, offline ``$HINDEX_HOME`` and upstream-layout checkpoints."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from .upstream_layouts import WRITERS


@pytest.fixture(autouse=True)
def isolated_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test gets an empty cache root and no network, unless it opts back in."""
    home = tmp_path / "hindex_home"
    monkeypatch.setenv("HINDEX_HOME", str(home))
    monkeypatch.setenv("HINDEX_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf_home"))
    torch.set_num_threads(2)
    return home


@pytest.fixture(scope="session")
def upstream_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict]]:
    """name -> (checkpoint path in the upstream layout, the trunk state dict inside it)."""
    root = tmp_path_factory.mktemp("upstream")
    out = {}
    for name, (writer, filename) in WRITERS.items():
        path = root / name / filename
        path.parent.mkdir()
        out[name] = (path, writer(path))
    return out
