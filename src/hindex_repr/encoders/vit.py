"""ViT encoders from MAE pretraining: vc1 (ViT-B/16, Ego4D+) and mvp (ViT-S/16, HOI).

Both output the class token after the final LayerNorm, which timm's
``VisionTransformer(num_classes=0, global_pool='token')`` computes as upstream does.
"""

from __future__ import annotations

from typing import Any

import timm
import torch
from torch import nn

from ..cfg import EncoderCfg, PreprocessCfg, Source
from ..registry import register_encoder
from .keys import unwrap


def filter_mae(obj: Any) -> dict[str, torch.Tensor]:
    """MAE-style checkpoint: ``{'model': state_dict}`` (or the bare state dict).

    Decoder and mask-token tensors belong to the pretraining decoder and are dropped; the
    remaining names are already timm's, so the load that follows is strict.
    """
    sd = unwrap(obj, ("model", "state_dict"), what="MAE ViT checkpoint")
    return {k: v for k, v in sd.items() if "decoder" not in k and "mask_token" not in k}


def build_vit_b16(cfg: EncoderCfg) -> nn.Module:
    """ViT-B/16: 768-d, depth 12, 12 heads, qkv bias, LayerNorm eps 1e-6, class token."""
    return timm.create_model("vit_base_patch16_224", pretrained=False, num_classes=0, global_pool="token")


def build_vit_s16_12heads(cfg: EncoderCfg) -> nn.Module:
    """MVP's ViT-S/16: 384-d, depth 12 and **12 heads** (timm's vit_small default is 6)."""
    return timm.create_model(
        "vit_small_patch16_224",
        pretrained=False,
        num_classes=0,
        global_pool="token",
        num_heads=12,
    )


VC1 = EncoderCfg(
    name="vc1",
    architecture="vit_base_patch16",
    feature_dim=768,
    input_size=224,
    sources=(
        Source(
            "hub",
            "facebook/vc1-base",
            filename="pytorch_model.bin",
            sha256="1321150ee7e45c5c1a8ea2bb6181cce87841f87f94ec69f0a451cfe4a63b77ba",
        ),
        Source("url", "https://dl.fbaipublicfiles.com/eai-vc/vc1_vitb.pth"),
    ),
    license="CC-BY-NC-4.0",
    paper="Majumdar et al., Where are we in the search for an Artificial Visual Cortex "
    "for Embodied Intelligence?, NeurIPS 2023",
    preprocess=PreprocessCfg(resize=256, crop=224, interpolation="bicubic"),
    notes="Feature = final norm(x)[:, 0] (class token after LayerNorm).",
)
register_encoder(VC1, filter_mae, aliases=("vc-1", "vc1-base"))(build_vit_b16)


MVP = EncoderCfg(
    name="mvp",
    architecture="vit_small_patch16 (12 heads)",
    feature_dim=384,
    input_size=224,
    sources=(
        Source(
            "url",
            "https://berkeley.box.com/shared/static/m93ynem558jo8vltlads5rcmnahgsyzr.pth",
            filename="mae_pretrain_hoi_vit_small.pth",
            md5="fe6e30eb4256fae298ea0a6c6b4c1ae7",
        ),
    ),
    license="MIT (ir413/mvp)",
    paper="Xiao et al., Masked Visual Pre-training for Motor Control, 2022 (vits-mae-hoi)",
    notes=(
        "MVP's vit_s16 uses 12 heads of 32 dims, not timm's 6 of 64: the tensor shapes are "
        "identical, so only the head count distinguishes the right model."
    ),
)
register_encoder(MVP, filter_mae, aliases=("mvp-vits",))(build_vit_s16_12heads)
