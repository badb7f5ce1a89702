"""N parallel Adroit workers, each with its own GL context.

gymnasium's AsyncVectorEnv hangs with the ``fork`` start method once a GL context exists
in the parent, so workers start with ``forkserver`` (Linux) or ``spawn``.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import sys
from typing import Any

import gymnasium as gym

from hindex_repr.errors import ConfigError

from ..tasks.spec import TaskSpec, get_task
from .factory import check_sim, make


def default_context() -> str:
    return "forkserver" if sys.platform.startswith("linux") else "spawn"


def make_vector(
    task: str | TaskSpec,
    num_envs: int,
    obs: str = "pixels",
    *,
    context: str | None = None,
    asynchronous: bool = True,
    **kwargs: Any,
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``make(task, obs, **kwargs)``; async workers unless told not to.

    ``sim="warp"`` (in ``kwargs``): ``num_envs`` worlds in one MuJoCo Warp model instead
    (``hindex_rl.envs.warp.WarpVectorEnv``: one process, every world stepped and rendered at
    once on the Warp device; ``context`` and ``asynchronous`` do not apply)."""
    if num_envs < 1:
        raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
    sim = kwargs.pop("sim", "mujoco")
    check_sim(sim, get_task(task))
    if sim == "warp":
        from .warp.vector import WarpVectorEnv

        return WarpVectorEnv(task, num_envs, obs, **kwargs)
    context = context or default_context()
    if context == "fork":
        raise ConfigError("the 'fork' start method hangs once a GL context exists; use 'forkserver' or 'spawn'")
    if context not in mp.get_all_start_methods():
        raise ConfigError(f"start method {context!r} is not available here: {mp.get_all_start_methods()}")
    fns = [functools.partial(make, task, obs, **kwargs) for _ in range(num_envs)]
    if not asynchronous:
        return gym.vector.SyncVectorEnv(fns)
    return gym.vector.AsyncVectorEnv(fns, context=context, shared_memory=True)
