"""Stage 2: self-supervised keypoint adaptation of a trunk's BatchNorm affine parameters."""

from .config import AdaptConfig
from .data import FramePairs, load_videos
from .loss import PerceptualLoss, load_vgg16_features
from .model import KeypointModel, expected_coordinates, gaussian_maps
from .trainer import Stage2Trainer, adapt, bn_shift_report, draw_keypoints
from .ttp import PENN_JOINT_SOURCES, load_head_init, ttp_checkpoint_filter

__all__ = [
    "PENN_JOINT_SOURCES",
    "AdaptConfig",
    "FramePairs",
    "KeypointModel",
    "PerceptualLoss",
    "Stage2Trainer",
    "adapt",
    "bn_shift_report",
    "draw_keypoints",
    "expected_coordinates",
    "gaussian_maps",
    "load_head_init",
    "load_vgg16_features",
    "load_videos",
    "ttp_checkpoint_filter",
]
