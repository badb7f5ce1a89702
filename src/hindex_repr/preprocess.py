"""Turn user images (numpy or torch, uint8 or float, NHWC or NCHW, any size) into encoder input.

Every encoder takes the same kind of input here; the per-encoder differences
(resize, crop, interpolation, normalisation) come from its ``PreprocessCfg``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from torchvision.transforms import InterpolationMode
from torchvision.transforms.v2 import functional as TF

from .cfg import PreprocessCfg

Layout = Literal["auto", "NHWC", "NCHW"]
ImageBatch = np.ndarray | torch.Tensor

_ACCEPTED = (
    "accepted: uint8 RGB images (0..255) or float images in [0, 1], as numpy arrays or "
    "torch tensors shaped (N, H, W, 3), (N, 3, H, W), (H, W, 3) or (3, H, W)"
)
_INTERP = {"bilinear": InterpolationMode.BILINEAR, "bicubic": InterpolationMode.BICUBIC}


def to_float_nchw(
    images: ImageBatch, device: torch.device | str | None = None, layout: Layout = "auto"
) -> torch.Tensor:
    """Validate ``images`` and return them as float32 (N, 3, H, W) in [0, 1] on ``device``.

    uint8 data is moved to the device before conversion (four times less to copy).
    Raises ``ValueError`` naming what was received and what is accepted.
    """
    if isinstance(images, np.ndarray):
        if images.dtype == object or not (images.dtype == np.uint8 or np.issubdtype(images.dtype, np.floating)):
            raise ValueError(f"images have dtype {images.dtype}; {_ACCEPTED}")
        # a read-only array (np.asarray of a PIL image) is copied: torch cannot wrap it safely
        x = torch.from_numpy(images if images.flags.writeable and images.flags.c_contiguous else np.array(images))
    elif isinstance(images, torch.Tensor):
        x = images
    else:
        raise ValueError(f"images are a {type(images).__name__}; {_ACCEPTED}")

    if x.dtype != torch.uint8 and not x.is_floating_point():
        raise ValueError(f"images have dtype {x.dtype}; {_ACCEPTED}")
    if x.ndim == 3:
        x = x.unsqueeze(0)
    if x.ndim != 4:
        raise ValueError(f"images have shape {tuple(x.shape)} (ndim {x.ndim}); {_ACCEPTED}")
    if x.shape[0] == 0:
        raise ValueError(f"images are an empty batch, shape {tuple(x.shape)}; {_ACCEPTED}")

    x = _to_nchw(x, layout)
    if x.shape[-2] == 0 or x.shape[-1] == 0:
        raise ValueError(f"images have zero height or width, shape {tuple(x.shape)}")

    x = x.to(device) if device is not None else x
    if x.dtype == torch.uint8:
        return x.float().div_(255.0)
    x = x.float()
    if not torch.isfinite(x).all():
        raise ValueError("images contain NaN or infinite values; " + _ACCEPTED)
    lo, hi = float(x.min()), float(x.max())
    if lo < 0.0 or hi > 1.0:
        raise ValueError(
            f"float images must lie in [0, 1] but range over [{lo:.4g}, {hi:.4g}]; "
            "pass uint8 frames as they are, or divide 0..255 floats by 255"
        )
    return x


def _to_nchw(x: torch.Tensor, layout: Layout) -> torch.Tensor:
    if layout == "NCHW":
        chw = True
    elif layout == "NHWC":
        chw = False
    elif layout == "auto":
        first, last = x.shape[1] == 3, x.shape[-1] == 3
        if first and last:
            raise ValueError(
                f"images of shape {tuple(x.shape)} could be NCHW or NHWC; pass layout='NCHW' or layout='NHWC'"
            )
        if not (first or last):
            raise ValueError(f"images of shape {tuple(x.shape)} have no RGB channel axis of size 3; " + _ACCEPTED)
        chw = first
    else:
        raise ValueError(f"layout must be 'auto', 'NHWC' or 'NCHW', not {layout!r}")
    if chw:
        if x.shape[1] != 3:
            raise ValueError(f"NCHW images need 3 channels, got shape {tuple(x.shape)}")
        return x
    if x.shape[-1] != 3:
        raise ValueError(f"NHWC images need 3 channels, got shape {tuple(x.shape)}")
    return x.permute(0, 3, 1, 2)


def apply_preprocess(x: torch.Tensor, cfg: PreprocessCfg) -> torch.Tensor:
    """Resize (shorter side), centre-crop and normalise a float (N, 3, H, W) batch in [0, 1]."""
    if cfg.resize is not None and min(x.shape[-2:]) != cfg.resize:
        x = TF.resize(x, [cfg.resize], interpolation=_INTERP[cfg.interpolation], antialias=cfg.antialias)
    if tuple(x.shape[-2:]) != (cfg.crop, cfg.crop):
        x = TF.center_crop(x, [cfg.crop, cfg.crop])
    if cfg.mean is not None and cfg.std is not None:
        x = TF.normalize(x, list(cfg.mean), list(cfg.std))
    return x.contiguous()
