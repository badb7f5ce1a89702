"""Stage-2 training data: pairs of distinct frames of one video, drawn uniformly.

Videos come from hindex demo-video files (``hindex-rl demos render``), a folder holding one
sub-folder of PNG/JPEG frames per episode (or frames directly), or mp4 files.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..videos import read_video_dataset

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def load_videos(path: str | os.PathLike[str]) -> list[np.ndarray]:
    """A list of uint8 (T, H, W, 3) videos from a file or folder; bad input raises ``DataError``."""
    p = Path(path)
    if not p.exists():
        raise DataError(f"videos path {p} does not exist")
    if p.is_file():
        videos = _from_file(p)
    else:
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in (".npz", ".mp4"))
        subdirs = sorted(d for d in p.iterdir() if d.is_dir())
        videos = []
        for f in files:
            videos += _from_file(f)
        for d in subdirs:
            if any(f.suffix.lower() in IMAGE_SUFFIXES for f in d.iterdir()):
                videos.append(_from_frames(d))
        if any(f.suffix.lower() in IMAGE_SUFFIXES for f in p.iterdir()):
            videos.append(_from_frames(p))
        if not videos:
            raise DataError(
                f"no videos in {p}: expected .npz demo videos, .mp4 files, or folders of "
                f"{'/'.join(IMAGE_SUFFIXES)} frames"
            )
    for i, v in enumerate(videos):
        if v.ndim != 4 or v.shape[-1] != 3 or v.dtype != np.uint8:
            raise DataError(f"video {i} of {p} has shape {v.shape} / dtype {v.dtype}; expected uint8 (T, H, W, 3)")
        if len(v) < 2:
            raise DataError(f"video {i} of {p} has {len(v)} frame(s); frame pairs need at least 2")
    return videos


def _from_file(f: Path) -> list[np.ndarray]:
    if f.suffix == ".npz":
        episodes, _ = read_video_dataset(f, keys=["frames"])
        return [e["frames"] for e in episodes]
    if f.suffix == ".mp4":
        import imageio.v2 as imageio

        return [np.stack([np.asarray(fr)[..., :3] for fr in imageio.get_reader(str(f))]).astype(np.uint8)]
    raise DataError(f"unsupported video file {f}: expected .npz or .mp4")


def _from_frames(folder: Path) -> np.ndarray:
    from PIL import Image

    files = sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    frames = [np.asarray(Image.open(f).convert("RGB")) for f in files]
    sizes = {fr.shape for fr in frames}
    if len(sizes) > 1:
        raise DataError(f"frames in {folder} have different sizes {sorted(sizes)}; resize them to one size")
    return np.stack(frames)


class FramePairs:
    """Samples (source, target) batches: a video, then two distinct uniform frames of it.

    ``max_frames`` keeps only each video's first frames (the release used 150 for door and
    hammer, 100 for pen). ``distinct_videos`` draws a batch's videos without replacement
    (the release's 8 distinct videos per batch), with replacement only when there are fewer
    videos than the batch; otherwise videos are drawn uniformly with replacement.
    """

    def __init__(
        self, videos: list[np.ndarray], seed: int = 0, *, max_frames: int | None = None, distinct_videos: bool = False
    ) -> None:
        if not videos:
            raise DataError("no videos to sample frame pairs from")
        if max_frames is not None and max_frames < 2:
            raise DataError(f"max_frames={max_frames}: frame pairs need at least 2 frames per video")
        self.videos = [v[:max_frames] for v in videos] if max_frames else videos
        self.distinct_videos = distinct_videos
        self.rng = np.random.default_rng(seed)

    def sample(self, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        src, tgt = [], []
        n = len(self.videos)
        if self.distinct_videos and batch_size <= n:
            picks = self.rng.choice(n, size=batch_size, replace=False)
        else:
            picks = self.rng.integers(0, n, batch_size)
        for v in picks:
            video = self.videos[v]
            i, j = self.rng.choice(len(video), size=2, replace=False)
            src.append(video[i])
            tgt.append(video[j])
        return np.stack(src), np.stack(tgt)

    def get_state(self) -> dict:
        return self.rng.bit_generator.state

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state
