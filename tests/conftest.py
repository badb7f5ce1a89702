"""Shared fixtures: an isolated, offline ``$HINDEX_HOME`` and upstream-layout checkpoints."""

from __future__ import annotations

from hindex_rl.envs import gl

gl.configure()  # before any test module imports mujoco (it fixes its GL backend at import)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
import torch  # noqa: E402

from .upstream_layouts import WRITERS  # noqa: E402


@pytest.hookimpl(tryfirst=True)  # before -m selects: a `slow` test is in the integration tier
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("slow") is not None and item.get_closest_marker("integration") is None:
            item.add_marker(pytest.mark.integration)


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


REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture
def shared_data(monkeypatch: pytest.MonkeyPatch) -> Path:
    """``../shared/data`` (demos, experts); the test is skipped when it is not beside the repo."""
    if not (SHARED_DATA / "adroit-demos").is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (expected ../shared beside the repo)")
    monkeypatch.setenv("HINDEX_DATA_DIR", str(SHARED_DATA))
    return SHARED_DATA


def _can_render() -> str | None:
    try:
        from hindex_rl.envs import make

        env = make("door", width=32, height=32)
        env.reset(seed=0)
        env.close()
    except Exception as exc:  # missing GL library, no display: skip rendering tests
        return f"{type(exc).__name__}: {exc}"
    return None


@pytest.fixture(scope="session")
def rendering() -> None:
    """Skip tests that need an OpenGL context when none can be created here."""
    why = _can_render()
    if why:
        pytest.skip(f"headless rendering unavailable: {why}")
