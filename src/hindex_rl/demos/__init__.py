"""Demonstrations: loading (npz / hand_dapg pickle), replay, demo videos, expert rollouts."""

from .dataset import Demo, DemoSet, DemosNotFoundError, load
from .experts import ExpertPolicy, generate, save_demos
from .replay import Episode, load_videos, render_demos, replay, save_videos, write_mp4

__all__ = [
    "Demo",
    "DemoSet",
    "DemosNotFoundError",
    "Episode",
    "ExpertPolicy",
    "generate",
    "load",
    "load_videos",
    "render_demos",
    "replay",
    "save_demos",
    "save_videos",
    "write_mp4",
]
