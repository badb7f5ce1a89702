"""Pictures a person would rather look at than read: frame contact sheets, learning curves."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hindex_repr.figures import atomic_save_image


def contact_sheet(
    rows: Sequence[np.ndarray],
    path: str | os.PathLike[str],
    *,
    columns: int = 8,
    labels: Sequence[str] | None = None,
) -> Path:
    """A PNG grid: one row per frame sequence, ``columns`` evenly spaced frames from each."""
    from PIL import Image, ImageDraw

    tiles = []
    for frames in rows:
        idx = np.linspace(0, len(frames) - 1, columns).round().astype(int)
        tiles.append(np.concatenate([frames[i] for i in idx], axis=1))
    h = max(t.shape[0] for t in tiles)
    sheet = np.concatenate([np.pad(t, ((0, h - t.shape[0]), (0, 0), (0, 0))) for t in tiles], axis=0)
    img = Image.fromarray(sheet)
    if labels:
        draw = ImageDraw.Draw(img)
        for r, text in enumerate(labels):
            draw.rectangle((0, r * h, 8 * len(text) + 6, r * h + 14), fill=(0, 0, 0))
            draw.text((3, r * h + 1), text, fill=(255, 255, 255))

    return atomic_save_image(img, path)
