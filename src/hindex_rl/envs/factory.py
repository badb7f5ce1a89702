"""``make``: one call from a task name (any suite) to its environment."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from hindex_repr.errors import ConfigError

from ..tasks.spec import TaskSpec, get_task


def make(task: str | TaskSpec, obs: str = "pixels", **kwargs: Any) -> Any:
    """A registered task's environment as the paper ran it (``hindex_rl.tasks.list_tasks()``).

    Keyword arguments (Adroit): ``camera`` or ``cameras`` (default: the task's paper cameras;
    the first is ``obs["pixels"]``, the others ``obs["pixels/<camera>"]``), ``width`` /
    ``height`` (default 256), ``reward`` (one of the task's rewards: ``"paper"``: H-InDex's;
    ``"v0"``: mj_envs v0 dense, the DAPG paper's; ``"dense"``: gymnasium-robotics' own),
    ``quality`` (``"auto"`` | ``"fast"`` | ``"full"``), ``max_episode_steps`` (default: the
    paper's horizon), ``extra_cameras``, ``background`` (an unseen scene, see
    ``hindex_rl.envs.backgrounds``).

    DexMV tasks take the same arguments except ``extra_cameras`` and ``background``, plus
    ``assets_dir`` (default ``$HINDEX_DEXMV_ASSETS``, then ``$HINDEX_DATA_DIR/dexmv``, then
    ``$HINDEX_HOME/dexmv``) and ``arena`` (1..10: H-InDex's unseen table textures; 0 the original).

    ``sim`` (``"mujoco"``, the default, or ``"warp"``): a single env always steps MuJoCo C; with
    ``"warp"`` its frames come from MuJoCo Warp's ray tracer, as the batched worlds of
    ``make_vector(..., sim="warp")`` are drawn (demo replay under ``--sim warp``).
    """
    spec = get_task(task)
    sim = kwargs.pop("sim", "mujoco")
    check_sim(sim, spec)
    if sim == "warp":
        kwargs["renderer"] = "warp"
    return builder_of(spec)(spec, obs, **kwargs)


SIMS = ("mujoco", "warp")
"""The simulators of the env layer: one MuJoCo C model per env (OpenGL frames), or MuJoCo Warp's
batched worlds (ray-traced frames on the device; ``hindex_rl.envs.warp``)."""


def check_sim(sim: str, spec: TaskSpec) -> None:
    """Refuse an unknown simulator, or ``warp`` for a task it does not run (DexMV), in one line."""
    if sim not in SIMS:
        raise ConfigError(f"sim={sim!r}: use one of {', '.join(SIMS)}")
    if sim == "warp" and spec.suite != "adroit":
        raise ConfigError(
            f"sim='warp' runs the Adroit tasks (door, hammer, pen, relocate); {spec.name} is a {spec.suite} task: "
            "use sim='mujoco'"
        )


def builder_of(spec: TaskSpec) -> Callable[..., Any]:
    """A task row's builder, imported from its import string where it names one."""
    if callable(spec.builder):
        return spec.builder
    module, _, name = str(spec.builder).partition(":")
    return getattr(importlib.import_module(module), name)
