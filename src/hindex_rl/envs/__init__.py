"""Adroit environments as the paper ran them (gymnasium + the maintained mujoco bindings)."""

from . import gl

gl.configure()  # before mujoco is imported anywhere below

from .adroit import AdroitEnv, make  # noqa: E402
from .cameras import CameraSpec  # noqa: E402
from .render import RenderConfig  # noqa: E402
from .tasks import TASKS, TaskSpec, episode_success, get_task  # noqa: E402
from .vector import make_vector  # noqa: E402

__all__ = [
    "TASKS",
    "AdroitEnv",
    "CameraSpec",
    "RenderConfig",
    "TaskSpec",
    "episode_success",
    "get_task",
    "make",
    "make_vector",
]
