"""Protocols of record, the published numbers, `hindex-rl verify`, and bf16 only where it is native."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from hindex_rl.bench import SweepConfig, build_report, get_protocol, load_references, run_sweep
from hindex_rl.config import TrainConfig
from hindex_rl.tasks import get_task


def test_the_hindex_protocol_runs_the_papers_budgets() -> None:
    p = get_protocol("hindex")
    refs = load_references("hindex-paper")
    budgets = {r.task: r for r in refs}
    assert sorted(budgets) == sorted(p.tasks) and p.seeds == (0, 1, 2)
    table = {row["task"]: int(row["env_steps"]) for row in _csv("hindex_paper_success.csv")}
    for task in p.tasks:
        cfg = p.train_config(TrainConfig(), task)
        spec = get_task(task)
        d = spec.defaults
        assert d.trajectories * d.iterations * spec.horizon == table[task], task
        assert cfg.learner == "dapg" and cfg.protocol == "hindex"


def _csv(name: str) -> list[dict]:
    import csv
    import io
    from importlib import resources

    text = resources.files("hindex_rl.bench").joinpath("published", name).read_text()
    return list(csv.DictReader(io.StringIO(text)))


def test_shipped_references_are_the_transcribed_files(shared_data) -> None:
    from importlib import resources

    for name in ("hindex_paper_success.csv", "cortexbench_adroit.csv", "rrl_logs_final_success.csv"):
        shipped = resources.files("hindex_rl.bench").joinpath("published", name).read_text()
        assert shipped == (shared_data.parent / "references" / name).read_text()
    # the README's averages: the unweighted row means are exactly 81.25 / 42.25 / 63.08 / 70.75 / 91.25, which
    # round half up to the paper's Average row 81.3 / 42.3 / 63.1 / 70.8 / 91.3
    from decimal import ROUND_HALF_UP, Decimal

    means = {e: sum(r.mean * 100 for r in load_references("hindex-paper") if r.encoder == e) / 12 for e in
             ("rrl", "r3m", "mvp", "vc1", "hindex")}  # fmt: skip
    assert list(means.values()) == pytest.approx([81.25, 42.25, 63.0833, 70.75, 91.25], abs=1e-3)
    paper = [Decimal(f"{v:.4f}").quantize(Decimal("0.1"), ROUND_HALF_UP) for v in means.values()]
    assert [str(v) for v in paper] == ["81.3", "42.3", "63.1", "70.8", "91.3"]
    readme = resources.files("hindex_rl.bench").joinpath("published", "README.md").read_text()
    assert "exactly 81.25 / 42.25 / 63.08 / 70.75 / 91.25" in readme
    assert "is **not** a spread over the 3 seeds" in readme


def test_explicit_flags_win_over_the_protocol() -> None:
    p = get_protocol("cortexbench")
    cfg = p.train_config(TrainConfig(num_demos=3, bc_epochs=2), "pen")
    assert (cfg.num_demos, cfg.bc_epochs, cfg.bc_batch_size, cfg.cameras) == (3, 2, 256, ("vil_camera",))
    assert (cfg.learner, cfg.protocol, cfg.policy_activation) == ("bc", "cortexbench", "relu")


def test_cortexbench_sweep_records_the_protocol_and_reports_best_beside_last3(shared_data, rendering, tmp_path):
    out = tmp_path / "cb"
    train = TrainConfig(num_demos=2, horizon=10, bc_epochs=4, bc_eval_every=2, eval_episodes=1, size=48)
    cfg = SweepConfig(encoders=("state",), tasks=("pen,relocate",), seeds=("100,200",), protocol="cortexbench",
                      train=train)  # fmt: skip
    doc = json.loads(run_sweep(cfg, out, progress=False).read_text())
    assert doc["protocol_record"]["statistic"] == "best" and doc["protocol_record"]["settings"]["bc_batch_size"] == 256
    assert any("Adroit_BC_config.yaml" in s for s in doc["protocol_record"]["sources"])
    run = json.loads((out / "pen__state__s100" / "config.json").read_text())["config"]
    assert (run["protocol"], run["learner"], run["bc_eval_every"], run["policy_hidden"]) == (
        "cortexbench", "bc", 2, [256, 256, 256])  # fmt: skip
    its = [line.split(",")[0] for line in (out / "pen__state__s100" / "metrics.csv").read_text().splitlines()[1:]]
    assert its == ["2", "4"]  # an evaluation every 2 epochs, the last after epoch 4
    md = build_report(out).read_text()
    assert "highest eval success seen during training" in md and "| last-3 mean | best during training |" in md
    row = next(r for r in csv_rows(out / "report" / "success_table.csv") if r["task"] == "pen")
    best = [
        max(float(x["eval_success"]) for x in csv_rows(out / f"pen__state__s{s}" / "metrics.csv")) for s in (100, 200)
    ]
    assert float(row["success_mean"]) == pytest.approx(np.mean(best)) and row["statistic"] == "best"


def csv_rows(path) -> list[dict]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# --- precision follows the hardware -------------------------------------------------------------


def test_bf16_has_one_meaning_and_without_native_support_warns_and_runs_fp32(monkeypatch) -> None:
    """``--bf16`` / ``precision`` resolve in one place (hindex_repr.hardware) for every backend:
    bf16 where native, else fp32 with one warning; ``auto`` silently fp32 there."""
    import torch

    import hindex_repr.hardware as hw
    from hindex_rl.agent import build_features

    monkeypatch.setattr(hw, "native_bf16", lambda device="cpu": (False, "CPU X has no native bf16"))
    with pytest.warns(UserWarning, match="bf16 asked for, but CPU X has no native bf16: running fp32"):
        assert hw.resolve_precision("bf16") == "fp32"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert hw.resolve_precision("auto") == "fp32"  # auto: silently fp32
    cfg, spec = TrainConfig(task="door", obs="encoder:rrl", weights="random", bf16=True).resolve()
    with pytest.warns(UserWarning, match="no native bf16"):
        fp32 = build_features(cfg, spec, device="cpu")
    assert fp32.pixels.encoder.dtype == torch.float32
    assert fp32.fingerprint()["extractors"]["pixels"]["dtype"] == "float32"
    monkeypatch.setattr(hw, "native_bf16", lambda device="cpu": (True, "CPU Y has amx_bf16"))
    assert hw.resolve_precision("bf16") == "bf16" and hw.resolve_precision("auto") == "bf16"
    assert hw.resolve_precision("fp32") == "fp32"
    bf16 = build_features(cfg, spec, device="cpu")
    assert bf16.pixels.encoder.dtype == torch.bfloat16  # torch backend: the encoder is cast
    out = bf16({"pixels": np.zeros((2, 64, 64, 3), np.uint8), "proprio": np.zeros((2, 24), np.float32)})
    assert out.dtype == torch.float32 and out.shape == (2, 2048 + 24)
    with pytest.raises(ValueError, match="precision must be 'fp32', 'bf16' or 'auto'"):
        hw.resolve_precision("fp16")


def test_native_bf16_reads_the_cpu_flags(monkeypatch) -> None:
    import hindex_repr.hardware as hw

    monkeypatch.setattr(hw, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    assert hw.native_bf16("cpu")[0] is False and hw.cpu_isa() == "AVX2"
    monkeypatch.setattr(hw, "cpu_flags", lambda: frozenset({"avx2", "avx512f", "avx512_bf16", "amx_bf16"}))
    assert hw.native_bf16("cpu")[0] is True and hw.cpu_isa() == "AMX"


def test_expert_policies_ship_in_the_package(monkeypatch) -> None:
    from hindex_rl.demos.experts import ExpertPolicy, bundled_data_dir

    monkeypatch.delenv("HINDEX_DATA_DIR", raising=False)
    for task in ("door", "hammer", "pen", "relocate"):
        assert (bundled_data_dir() / "adroit-experts" / f"{task}_expert.npz").is_file()
        pol = ExpertPolicy.for_task(task)
        assert pol.mean(np.zeros(get_task(task).state_dim)).shape == (get_task(task).act_dim,)
    assert (bundled_data_dir() / "adroit-experts" / "LICENSE-hand_dapg.txt").is_file()


# --- CortexBench's frame history ------------------------------------------------------------------


def flare_by_hand(embs: list[np.ndarray], proprio: np.ndarray) -> np.ndarray:
    """eai-vc's fuse_embeddings_flare on a window, then proprio (written out independently)."""
    parts = [embs[i + 1] - embs[i] for i in range(len(embs) - 1)] + [embs[-1], proprio]
    return np.concatenate(parts)


def test_frame_history_is_cortexbenchs_flare_fusion() -> None:
    from hindex_rl.features import FrameHistory

    rng = np.random.default_rng(0)
    pix, prop = rng.normal(size=(6, 4)).astype(np.float32), rng.normal(size=(6, 2)).astype(np.float32)
    feats = np.concatenate([pix, prop], axis=1)  # CombinedFeatures' order: pixels, then proprio
    hist = FrameHistory(3, slice(0, 4), 6)
    got = hist.episode(feats)
    assert got.shape == (6, 3 * 4 + 2) and hist.out_dim == 14
    buffer: list[np.ndarray] = []
    for t in range(6):  # the gym wrapper: first frame copied k times, then a sliding window
        buffer = [pix[0]] * 3 if t == 0 else [*buffer[1:], pix[t]]
        np.testing.assert_allclose(got[t], flare_by_hand(buffer, prop[t]), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(FrameHistory(1, slice(0, 4), 6).episode(feats), feats)


def test_a_pixel_run_with_frame_history_trains_and_reloads(shared_data, rendering, tmp_path) -> None:
    from hindex_rl import load_run
    from hindex_rl.trainer import train

    cfg = TrainConfig(task="door", obs="encoder:tests.factory_encoders:tiny_cnn", learner="bc", demos="expert",
                      num_demos=1, horizon=6, demo_steps=6, eval_episodes=2, size=48, bc_epochs=2,
                      frame_history=3)  # fmt: skip
    metrics = train(cfg, tmp_path / "run", progress=False)
    logged = csv_rows(metrics)[-1]
    run = load_run(tmp_path / "run")
    assert run.policy.obs_dim == 3 * 16 + 24
    assert run.evaluate(2).success_rate == pytest.approx(float(logged["eval_success"]))
    assert run.evaluate(2).mean_return == pytest.approx(float(logged["eval_return"]), rel=1e-5)
    with pytest.raises(Exception, match="frame_history=3 fuses encoder features"):
        TrainConfig(frame_history=3).resolve()
