"""Stage-2 training loop: BN-affine adaptation of the trunk through keypoint reconstruction.

Trainable: the trunk's BatchNorm weight/bias only (running statistics and convolutions
frozen) plus the whole keypoint head, encoders and decoder. Adam lr 1e-4, batch 8, 100k
iterations by default (the paper's). Writes OUT/adapter.safetensors, a resumable checkpoint,
loss.csv, loss.png and keypoint grids.
"""

from __future__ import annotations

import colorsys
import csv
import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from ..adapters import bn_layers, freeze_all_but_bn_affine, save_adapter
from ..encoder import ResNetEncoder
from ..serialization import (
    atomic_write_json,
    flatten_optimizer,
    read_safetensors,
    save_safetensors_atomic,
    unflatten_optimizer,
)
from .data import FramePairs, load_videos
from .loss import PerceptualLoss
from .model import KeypointModel


@dataclass
class AdaptConfig:
    """Stage-2 run settings (written to OUT/config.json)."""

    videos: str
    """Demo-video .npz, mp4, or a folder of frame folders."""
    encoder: str = "frankmocap_hand"
    """Trunk to adapt (a ResNet zoo encoder)."""
    weights: str = "official"
    """'official', 'random' (random init, flagged) or a file path."""
    task: str | None = None
    iters: int = 100_000
    batch_size: int = 8
    lr: float = 1e-4
    num_keypoints: int = 30
    sigma: float = 2.0
    perceptual: str = "vgg16"
    """'vgg16' (the paper's perceptual loss) or 'pixel' (no VGG weights needed)."""
    vgg_weights: str = "official"
    checkpoint_every: int = 1000
    """Iterations between checkpoints and keypoint images."""
    seed: int = 0
    device: str | None = None
    channels_last: bool = False
    bf16: bool = False
    """bfloat16 autocast (where supported); an option, not the default."""
    extra: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        errs = []
        if self.iters < 1:
            errs.append(f"iters={self.iters}: must be >= 1")
        if self.batch_size < 1:
            errs.append(f"batch_size={self.batch_size}: must be >= 1")
        if self.perceptual not in ("vgg16", "pixel"):
            errs.append(f"perceptual={self.perceptual!r}: use 'vgg16' or 'pixel'")
        if self.checkpoint_every < 1:
            errs.append(f"checkpoint_every={self.checkpoint_every}: must be >= 1")
        if errs:
            raise ValueError("invalid stage-2 config: " + "; ".join(errs))


class Stage2Trainer:
    def __init__(
        self,
        cfg: AdaptConfig,
        out: str | Path,
        *,
        encoder: ResNetEncoder | None = None,
        trunk_channels: int = 2048,
        trunk_stride: int = 32,
        base_channels: int = 32,
        progress: bool = True,
    ) -> None:
        from ..load import load_encoder

        cfg.validate()
        self.cfg, self.out, self.progress = cfg, Path(out), progress
        self.out.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(cfg.seed)
        self.device = torch.device(cfg.device or ("cuda" if torch.cuda.is_available() else "cpu"))
        if encoder is None:
            encoder = load_encoder(cfg.encoder, weights=None if cfg.weights == "random" else cfg.weights)
            if not isinstance(encoder, ResNetEncoder):
                raise ValueError(f"stage 2 adapts BatchNorm trunks; {cfg.encoder!r} has no BN layer4 map")
        self.encoder = encoder
        self.encoder.requires_grad_(False)
        self.stats = freeze_all_but_bn_affine(self.encoder)
        save_safetensors_atomic(self.out / "base_bn.safetensors", {k: v.detach() for k, v in self._bn_affine().items()})
        self.model = KeypointModel(
            self.encoder,
            trunk_channels=trunk_channels,
            trunk_stride=trunk_stride,
            num_keypoints=cfg.num_keypoints,
            sigma=cfg.sigma,
            base_channels=base_channels,
        ).to(self.device)
        if cfg.channels_last:
            self.model.to(memory_format=torch.channels_last)
        self.loss = PerceptualLoss(
            cfg.perceptual, vgg_weights=None if cfg.vgg_weights == "random" else cfg.vgg_weights
        ).to(self.device)
        params = [p for p in self.model.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(params, lr=cfg.lr)
        self.pairs = FramePairs(load_videos(cfg.videos), seed=cfg.seed)
        self.iteration = 0
        self.pipeline_params = sum(p.numel() for p in self.model.parameters())
        atomic_write_json(
            self.out / "config.json",
            {
                "adapt": dataclasses.asdict(cfg),
                "encoder": {
                    "name": self.encoder.name,
                    "pretrained": self.encoder.pretrained,
                    "weights_sha256": self.encoder.weights_sha256,
                },
                "trainable_bn_affine": self.stats.trainable,
                "trunk_parameters": self.stats.total,
                "pipeline_parameters": self.pipeline_params,
                "bn_fraction_of_trunk": self.stats.fraction,
                "bn_fraction_of_pipeline": self.stats.trainable / self.pipeline_params,
            },
        )

    def _bn_affine(self) -> dict[str, torch.Tensor]:
        out = {}
        for name, m in bn_layers(self.encoder):
            out[f"{name}.weight"], out[f"{name}.bias"] = m.weight, m.bias
        return out

    def _batch(self) -> tuple[torch.Tensor, torch.Tensor]:
        src, tgt = self.pairs.sample(self.cfg.batch_size)
        pre = self.encoder.preprocess
        fmt = torch.channels_last if self.cfg.channels_last else torch.contiguous_format
        return (
            pre(src).to(self.device).contiguous(memory_format=fmt),
            pre(tgt).to(self.device).contiguous(memory_format=fmt),
        )

    def step(self) -> tuple[float, dict[str, torch.Tensor], torch.Tensor]:
        """One optimiser step; returns (loss, model outputs, targets)."""
        self.model.train()
        src, tgt = self._batch()
        ctx = (
            torch.autocast(self.device.type, dtype=torch.bfloat16)
            if self.cfg.bf16
            else torch.autocast(self.device.type, enabled=False)
        )
        with ctx:
            out = self.model(src, tgt)
            # the decoder reconstructs the (unnormalised) [0, 1] target the trunk saw
            loss = self.loss(out["reconstruction"].float(), _to_unit(tgt, self.encoder).float())
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"stage-2 loss is {float(loss)} at iteration {self.iteration}; "
                f"the last good checkpoint is {self.out / 'checkpoint.safetensors'}"
            )
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.iteration += 1
        return loss.item(), out, tgt

    # --- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self) -> Path:
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        tensors |= {f"loss.{k}": v for k, v in self.loss.state_dict().items() if k == "running"}
        opt_tensors, opt_meta = flatten_optimizer(self.optimizer, "opt")
        tensors |= opt_tensors
        tensors["rng.torch"] = torch.get_rng_state()
        state = {"iteration": self.iteration, "opt": opt_meta, "pairs_rng": self.pairs.get_state()}
        return save_safetensors_atomic(
            self.out / "checkpoint.safetensors",
            tensors,
            {"hindex.format": "stage2-checkpoint", "state": json.dumps(state)},
        )

    def load_checkpoint(self) -> None:
        tensors, meta = read_safetensors(self.out / "checkpoint.safetensors")
        state = json.loads(meta["state"])
        self.model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        self.loss.running.copy_(tensors["loss.running"])
        unflatten_optimizer(self.optimizer, tensors, state["opt"], "opt")
        torch.set_rng_state(tensors["rng.torch"])
        self.pairs.set_state(state["pairs_rng"])
        self.iteration = state["iteration"]

    # --- the run ---------------------------------------------------------------------------

    def run(self, *, resume: bool = False) -> Path:
        log_path = self.out / "loss.csv"
        if resume and (self.out / "checkpoint.safetensors").is_file():
            self.load_checkpoint()
            rows = _read_csv(log_path) if log_path.is_file() else []
            rows = [r for r in rows if int(r["iteration"]) <= self.iteration]
        else:
            rows = []
        with open(log_path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["iteration", "loss", "raw_loss", "wall_s"])
            w.writeheader()
            w.writerows(rows)
        t0 = time.perf_counter() - (float(rows[-1]["wall_s"]) if rows else 0.0)
        bar = tqdm(total=self.cfg.iters, initial=self.iteration, desc="stage 2", unit="it", disable=not self.progress)
        loss = float("nan")
        try:
            while self.iteration < self.cfg.iters:
                loss, out, tgt = self.step()
                with open(log_path, "a", newline="") as f:
                    csv.writer(f).writerow(
                        [self.iteration, f"{loss:.6g}", f"{self.loss.last_raw:.6g}", f"{time.perf_counter() - t0:.3f}"]
                    )
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4f}", raw=f"{self.loss.last_raw:.4g}")
                if self.iteration % self.cfg.checkpoint_every == 0 or self.iteration == self.cfg.iters:
                    self.save_checkpoint()
                    draw_keypoints(
                        _to_unit(tgt, self.encoder),
                        out["y"],
                        out["x"],
                        4,
                        self.out / f"keypoints_{self.iteration:06d}.png",
                    )
        finally:
            bar.close()
        adapter = save_adapter(
            self.encoder,
            self.out / "adapter.safetensors",
            task=self.cfg.task,
            metadata={
                "iterations": self.iteration,
                "final_loss": loss,
                "perceptual": self.cfg.perceptual,
                "videos": str(self.cfg.videos),
                "num_keypoints": self.cfg.num_keypoints,
            },
        )
        plot_loss(log_path, self.out / "loss.png")
        return adapter


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _to_unit(x: torch.Tensor, encoder) -> torch.Tensor:
    """Undo the encoder's mean/std normalisation (identity for the hand encoders)."""
    p = encoder.cfg.preprocess
    if p.mean is None:
        return x
    mean = torch.tensor(p.mean, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(p.std, device=x.device).view(1, 3, 1, 1)
    return x * std + mean


def draw_keypoints(
    images: torch.Tensor, y: torch.Tensor, x: torch.Tensor, scale: float, path: Path, limit: int = 4
) -> Path:
    """A PNG grid of frames with their detected keypoints (the paper's keypoint figure)."""
    from PIL import Image, ImageDraw

    imgs = (images[:limit].detach().float().clamp(0, 1).permute(0, 2, 3, 1).cpu().numpy() * 255).astype(np.uint8)
    # keypoint k sits at the centre of heatmap cell (y, x): pixel ((y + 0.5) * scale)
    ys = (y[:limit].detach().float().cpu().numpy() + 0.5) * scale
    xs = (x[:limit].detach().float().cpu().numpy() + 0.5) * scale
    tiles = []
    palette = [tuple(int(255 * c) for c in colorsys.hsv_to_rgb(k / y.shape[1], 0.9, 1.0)) for k in range(y.shape[1])]
    for img, yy, xx in zip(imgs, ys, xs, strict=True):
        im = Image.fromarray(img)
        d = ImageDraw.Draw(im)
        for k, (py, px) in enumerate(zip(yy, xx, strict=True)):
            d.ellipse((px - 3, py - 3, px + 3, py + 3), outline=palette[k], width=2)
        tiles.append(np.asarray(im))
    Image.fromarray(np.concatenate(tiles, axis=1)).save(path)
    return path


def plot_loss(csv_path: Path, png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _read_csv(csv_path)
    it = [int(r["iteration"]) for r in rows]
    loss = [float(r["raw_loss"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(it, loss, lw=0.8, alpha=0.5, label="loss")
    if len(loss) > 20:
        k = max(len(loss) // 50, 5)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax.plot(it[k - 1 :], smooth, lw=2, label=f"mean of {k}")
    ax.set(xlabel="iteration", ylabel="reconstruction loss (raw terms, summed)", title="stage 2", yscale="log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def bn_shift_report(run: str | Path) -> tuple[list[dict], Path]:
    """How far each BN layer's gamma/beta moved from the base (the paper's layer-wise figure)."""
    from ..adapters import read_adapter

    run = Path(run)
    tensors, _ = read_adapter(run / "adapter.safetensors")
    base_sd, _ = read_safetensors(run / "base_bn.safetensors")
    rows = []
    names = [k[: -len(".weight")] for k in base_sd if k.endswith(".weight")]
    for name in names:
        g0, b0 = base_sd[f"{name}.weight"], base_sd[f"{name}.bias"]
        g1, b1 = tensors[f"{name}.weight"], tensors[f"{name}.bias"]
        rows.append(
            {
                "layer": name,
                "gamma_shift": float((g1 - g0).abs().mean()),
                "beta_shift": float((b1 - b0).abs().mean()),
                "gamma_rel": float((g1 - g0).norm() / (g0.norm() + 1e-12)),
            }
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(12, 3.5))
    idx = np.arange(len(rows))
    ax.bar(idx - 0.2, [r["gamma_shift"] for r in rows], 0.4, label="mean |Δγ|")
    ax.bar(idx + 0.2, [r["beta_shift"] for r in rows], 0.4, label="mean |Δβ|")
    ax.set(xlabel="BatchNorm layer (input -> output)", ylabel="shift from base", title="stage-2 BN affine shift")
    ax.legend()
    fig.tight_layout()
    png = run / "bn_shift.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return rows, png
