"""Figures and images written atomically (a killed write leaves no 0-byte PNG), without pyplot."""

from __future__ import annotations

import io as _io
import os
from pathlib import Path
from typing import Any

import numpy as np

from .io import atomic_write_bytes


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **kwargs: Any) -> tuple[Any, Any]:
    """(figure, axes) without pyplot, so writing plots never changes a notebook's backend."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def atomic_savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Save a matplotlib figure as PNG atomically (a killed write leaves no 0-byte image)."""
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


def atomic_save_image(image: Any, path: str | os.PathLike[str]) -> Path:
    """Save a PIL image (or a uint8 HxWx3 array) as PNG atomically."""
    if isinstance(image, np.ndarray):
        from PIL import Image

        image = Image.fromarray(image)
    buf = _io.BytesIO()
    image.save(buf, format="png")
    return atomic_write_bytes(path, buf.getvalue())
