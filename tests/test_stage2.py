"""Stage 2: keypoint model shapes and maths, BN-only adaptation, learning, resume, bad input."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from torch import nn

from hindex_repr import EncoderCfg, PreprocessCfg, ResNetEncoder, load_encoder
from hindex_repr.adapters import read_adapter
from hindex_repr.cli import main
from hindex_repr.rundir import validate_run_dir
from hindex_repr.stage2 import AdaptConfig, KeypointModel, Stage2Trainer, bn_shift_report, expected_coordinates
from hindex_repr.stage2.data import load_videos


def test_shapes_end_to_end_resnet50() -> None:
    enc = load_encoder("frankmocap_hand", weights=None)
    m = KeypointModel(enc).eval()
    x = torch.rand(1, 3, 224, 224)
    with torch.no_grad():
        assert enc.forward_spatial(x).shape == (1, 2048, 7, 7)
        assert m.deconv(enc.forward_spatial(x)).shape == (1, 256, 56, 56)
        out = m(x, x)
        assert m.appearance_encoder(x).shape == (1, 256, 28, 28)
        up = nn.functional.interpolate(out["gaussians"], scale_factor=4, mode="bilinear")
        assert m.keypoint_encoder(up).shape == (1, 256, 28, 28)
    assert out["heatmaps"].shape == (1, 30, 56, 56) and out["gaussians"].shape == (1, 30, 56, 56)
    assert out["reconstruction"].shape == (1, 3, 224, 224)
    assert sum(p.numel() for p in m.parameters()) == 38_752_353


def test_expected_coordinates_on_a_known_peak() -> None:
    h = torch.zeros(1, 2, 56, 56)
    h[0, 0, 10, 20] = 200.0
    h[0, 1, 40, 5] = 200.0
    y, x = expected_coordinates(h)
    torch.testing.assert_close(y, torch.tensor([[10.0, 40.0]]), atol=1e-3, rtol=0)
    torch.testing.assert_close(x, torch.tensor([[20.0, 5.0]]), atol=1e-3, rtol=0)
    flat = torch.zeros(1, 1, 8, 8)  # uniform heatmap -> the grid centre
    y, x = expected_coordinates(flat)
    assert float(y) == pytest.approx(3.5) and float(x) == pytest.approx(3.5)


class TinyTrunk(nn.Module):
    """A small BN backbone with ResNet-like attributes: one stride-2 conv per width
    (default: stride 8, 32 channels)."""

    def __init__(self, widths: tuple[int, ...] = (16, 32, 32)) -> None:
        super().__init__()
        layers = []
        c = 3
        for out in widths:
            layers += [nn.Conv2d(c, out, 3, 2, 1, bias=False), nn.BatchNorm2d(out), nn.ReLU()]
            c = out
        self.body = nn.Sequential(*layers)


class TinyEncoder(ResNetEncoder):
    def forward_spatial(self, x):
        return self.trunk.body(x)


def tiny_encoder(seed: int = 0, widths: tuple[int, ...] = (16, 32, 32), size: int = 32) -> TinyEncoder:
    torch.manual_seed(seed)
    cfg = EncoderCfg(
        name="tiny",
        architecture="tiny",
        feature_dim=widths[-1],
        input_size=size,
        preprocess=PreprocessCfg(resize=None, crop=size, mean=None, std=None),
        spatial=True,
    )
    return TinyEncoder(cfg, TinyTrunk(widths), pretrained=False)


def blob_video(n: int = 48, size: int = 32) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    cy, cx = 16 + 9 * np.sin(t), 16 + 9 * np.cos(t)
    yy, xx = np.mgrid[0:size, 0:size]
    frames = np.full((n, size, size, 3), 230, np.uint8)
    for i in range(n):
        blob = (yy - cy[i]) ** 2 + (xx - cx[i]) ** 2 < 9
        frames[i][blob] = (220, 20, 20)
    return frames, np.stack([cy, cx], 1)


def write_video(path, frames) -> None:
    from hindex_rl.demos.replay import Episode, save_videos

    eps = [
        Episode(
            actions=np.zeros((len(frames) - 1, 1)),
            rewards=np.zeros(len(frames) - 1),
            goal=np.zeros(len(frames) - 1, bool),
            states=np.zeros((len(frames), 1)),
            proprio=np.zeros((len(frames), 24), np.float32),
            frames=frames,
        )
    ]
    save_videos(path, eps, {"task": "blob"})


def test_only_bn_affine_of_the_trunk_changes(tmp_path) -> None:
    frames = np.random.default_rng(0).integers(0, 256, (3, 240, 240, 3), dtype=np.uint8)
    write_video(tmp_path / "v.npz", frames)
    enc = load_encoder("frankmocap_hand", weights=None)
    before = {k: v.clone() for k, v in enc.trunk.state_dict().items()}
    tr = Stage2Trainer(
        AdaptConfig(videos=str(tmp_path / "v.npz"), iters=2, batch_size=1, perceptual="pixel", lr=1e-2),
        tmp_path / "run",
        encoder=enc,
        progress=False,
    )
    tr.step()
    tr.step()
    after = enc.trunk.state_dict()
    bn_affine = {n for n, p in enc.trunk.named_parameters() if p.requires_grad}
    moved = {k for k in after if not torch.equal(before[k], after[k])}
    assert moved and moved <= bn_affine  # convs and running statistics are bit-identical
    assert all(not m.training for m in enc.trunk.modules() if isinstance(m, nn.BatchNorm2d))


@pytest.mark.integration
def test_keypoints_learn_a_moving_blob(tmp_path) -> None:
    frames, centres = blob_video()
    write_video(tmp_path / "blob.npz", frames)
    cfg = AdaptConfig(
        videos=str(tmp_path / "blob.npz"),
        iters=400,
        batch_size=8,
        lr=2e-3,
        perceptual="pixel",
        num_keypoints=4,
        sigma=1.0,
        checkpoint_every=400,
        task="blob",
    )
    tr = Stage2Trainer(
        cfg,
        tmp_path / "run",
        encoder=tiny_encoder(),
        trunk_channels=32,
        trunk_stride=8,
        base_channels=8,
        progress=False,
    )
    adapter = tr.run()
    with open(tmp_path / "run" / "metrics.csv") as f:
        loss = [float(r["raw_loss"]) for r in csv.DictReader(f)]
    assert np.mean(loss[-40:]) < 0.5 * np.mean(loss[:40])
    tr.model.eval()
    with torch.no_grad():
        _, y, x = tr.model.detect(tr.encoder.preprocess(frames))
    # some keypoint follows the blob: its coordinates correlate with the blob centre
    corr_y = [abs(np.corrcoef(y[:, k].numpy(), centres[:, 0])[0, 1]) for k in range(4)]
    corr_x = [abs(np.corrcoef(x[:, k].numpy(), centres[:, 1])[0, 1]) for k in range(4)]
    assert max(min(a, b) for a, b in zip(corr_y, corr_x, strict=True)) > 0.8
    _, meta = read_adapter(adapter)
    assert meta["hindex.task"] == "blob" and '"iterations": 400' in meta["hindex.user"]
    assert (tmp_path / "run" / "loss.png").is_file() and (tmp_path / "run" / "keypoints_000400.png").is_file()
    rows, png = bn_shift_report(tmp_path / "run")
    assert len(rows) == 3 and max(r["gamma_shift"] for r in rows) > 0 and png.is_file()
    summary = validate_run_dir(tmp_path / "run", "stage2")
    assert summary.done["iteration"] == summary.checkpoint_iteration == summary.last_iteration == 400
    assert summary.config["iters"] == 400 and summary.document["encoder"]["pretrained"] is False


def test_resume_continues_exactly(tmp_path) -> None:
    frames, _ = blob_video(12)
    write_video(tmp_path / "b.npz", frames)

    def cfg(iters):
        return AdaptConfig(
            videos=str(tmp_path / "b.npz"),
            iters=iters,
            batch_size=4,
            perceptual="pixel",
            num_keypoints=3,
            sigma=1.0,
            checkpoint_every=2,
        )

    def tiny_trainer(iters: int, run: str, mode: str = "new") -> Stage2Trainer:
        return Stage2Trainer(
            cfg(iters),
            tmp_path / run,
            mode=mode,
            encoder=tiny_encoder(),
            trunk_channels=32,
            trunk_stride=8,
            base_channels=8,
            progress=False,
        )

    tiny_trainer(4, "a").run()
    tiny_trainer(2, "b").run()  # stops after 2 iterations, as if killed there
    assert (tmp_path / "b" / "adapter.safetensors").exists()
    resumed = tiny_trainer(4, "b", mode="resume")
    assert not (tmp_path / "b" / "adapter.safetensors").exists()  # stale while the run continues
    assert not (tmp_path / "b" / "DONE.json").exists()
    resumed.run()
    la = (tmp_path / "a" / "metrics.csv").read_text().splitlines()
    lb = (tmp_path / "b" / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[:2] for r in la] == [r.split(",")[:2] for r in lb]
    ta, _ = read_adapter(tmp_path / "a" / "adapter.safetensors")
    tb, _ = read_adapter(tmp_path / "b" / "adapter.safetensors")
    assert all(torch.equal(ta[k], tb[k]) for k in ta)


def test_bad_inputs_give_clear_errors(tmp_path) -> None:
    from PIL import Image

    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no videos"):
        load_videos(tmp_path / "empty")
    one = tmp_path / "one" / "ep0"
    one.mkdir(parents=True)
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(one / "0.png")
    with pytest.raises(ValueError, match="at least 2"):
        load_videos(tmp_path / "one")
    mixed = tmp_path / "mixed" / "ep0"
    mixed.mkdir(parents=True)
    Image.fromarray(np.zeros((8, 8, 3), np.uint8)).save(mixed / "0.png")
    Image.fromarray(np.zeros((9, 8, 3), np.uint8)).save(mixed / "1.png")
    with pytest.raises(ValueError, match="different sizes"):
        load_videos(tmp_path / "mixed")
    with pytest.raises(ValueError, match="does not exist"):
        load_videos(tmp_path / "nope")
    assert (
        main(
            [
                "adapt",
                "--videos",
                str(tmp_path / "empty"),
                "--out",
                str(tmp_path / "r"),
                "--weights",
                "random",
                "--perceptual",
                "pixel",
                "--iters",
                "1",
            ]
        )
        == 2
    )
