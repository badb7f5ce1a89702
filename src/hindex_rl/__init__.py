"""hindex_rl: Adroit tasks from pixels, demonstrations, and DAPG on any hindex_repr encoder.

Importing ``hindex_rl`` selects a headless GL backend (EGL with a GPU, OSMesa on CPU) unless
``MUJOCO_GL`` is set, so import it before ``mujoco``.
"""

from hindex_repr import __version__

from . import demos
from .config import TASK_DEFAULTS, TrainConfig
from .envs import TASKS, AdroitEnv, make, make_vector
from .features import EncoderFeatures, FeatureExtractor, StateFeatures, make_features
from .run import Trainer, TrainingDiverged, train

__all__ = [
    "TASKS",
    "TASK_DEFAULTS",
    "AdroitEnv",
    "EncoderFeatures",
    "FeatureExtractor",
    "StateFeatures",
    "TrainConfig",
    "Trainer",
    "TrainingDiverged",
    "__version__",
    "demos",
    "make",
    "make_features",
    "make_vector",
    "train",
]
