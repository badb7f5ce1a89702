"""The task registry: one ``TaskSpec`` row per task, grouped in suites (``adroit``, ``dexmv``).

Importing this package registers every suite's tasks (no lazy registry import); it does not
import mujoco.
"""

from . import adroit, dexmv
from .spec import (
    CameraSpec,
    DemoSources,
    PaperDefaults,
    SuccessRule,
    TaskSpec,
    camera_key,
    get_task,
    list_suites,
    list_tasks,
    register_task,
    unregister_task,
)

__all__ = [
    "CameraSpec",
    "DemoSources",
    "PaperDefaults",
    "SuccessRule",
    "TaskSpec",
    "adroit",
    "camera_key",
    "dexmv",
    "get_task",
    "list_suites",
    "list_tasks",
    "register_task",
    "unregister_task",
]
