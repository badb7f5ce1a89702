"""Adroit tasks from pixels or state, with the paper's cameras, rewards and success rules.

The environment reads everything task-specific from its ``TaskSpec`` (``hindex_rl.tasks``).
"""

from __future__ import annotations

import functools
import importlib
from typing import Any, ClassVar

import mujoco
import numpy as np

from ..tasks.spec import CameraSpec, TaskSpec
from .cameras import model_with_cameras
from .render import Quality
from .task_env import ObsMode, TaskEnv


def _sim_class(path: str) -> type:
    module, _, name = path.partition(":")
    _silence_adroit_reward_notice()
    return getattr(importlib.import_module(module), name)


def _silence_adroit_reward_notice() -> None:
    """gymnasium-robotics prints, on import, that its Adroit v1 dense rewards changed in 1.2.1.

    hindex accounts for it: the paper's and v0 rewards are computed here (``hindex_rl.tasks.adroit``),
    and ``reward="dense"`` is documented as gymnasium-robotics' own. So the notice is dropped.
    """
    try:
        import farama_notifications
    except ImportError:
        return
    farama_notifications.notifications.pop("gymnasium_robotics", None)


@functools.cache
def _camera_env_class(base: type) -> type:
    """``base`` (a gymnasium-robotics env) whose model is compiled with extra cameras."""

    class WithCameras(base):  # type: ignore[misc, valid-type]
        def __init__(self, extra_cameras: tuple[CameraSpec, ...], background: int | None = None, **kwargs: Any) -> None:
            self._extra_cameras = extra_cameras
            self._background = background
            super().__init__(**kwargs)

        def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
            model = model_with_cameras(self.fullpath, self._extra_cameras, background=self._background)
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
            return model, mujoco.MjData(model)

    WithCameras.__name__ = WithCameras.__qualname__ = f"{base.__name__}WithCameras"
    return WithCameras


class AdroitEnv(TaskEnv):
    """An Adroit task as the paper ran it.

    Observations: ``obs="state"`` gives gymnasium-robotics' state vector; ``obs="pixels"``
    gives ``{"pixels": uint8 (H, W, 3), "proprio": float32 (24,), "state": float64 vector}``,
    plus ``"pixels/<camera>"`` for each camera after the first when ``cameras`` names several.
    ``info`` carries ``goal_achieved`` (this step, the paper's rule), ``goal_steps`` (so far)
    and ``episode_success`` (goal held on more than 25 steps; pen: 20), and ``goal_steps_<name>``
    for each of the task's alternative success rules (``TaskSpec.alt_goals``).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str | TaskSpec,
        obs: ObsMode = "pixels",
        *,
        camera: str | None = None,
        cameras: tuple[str, ...] | None = None,
        width: int = 256,
        height: int = 256,
        reward: str = "paper",
        quality: Quality = "auto",
        max_episode_steps: int | None = None,
        extra_cameras: tuple[CameraSpec, ...] = (),
        background: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        spec = self._init_task(task, obs, reward, max_episode_steps, camera, cameras)
        cls = _camera_env_class(_sim_class(spec.sim.env_class))
        self.background = background
        self.sim = cls(
            extra_cameras=spec.extra_cameras + tuple(extra_cameras),
            background=background,
            reward_type="dense",
            width=width,
            height=height,
        )
        self.model, self.data = self.sim.model, self.sim.data
        self._init_rendering(width, height, quality, render_mode)
        self._init_spaces(self.sim.action_space, self.sim.observation_space, width, height)

    # --- gymnasium API -------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        state, info = self.sim.reset(seed=seed, options=options)
        return self._observe(state), {**info, **self._reset_goals()}

    def step(self, action):
        state, dense, _, _, inner = self.sim.step(action)
        goals = self._count_goals(self.sim)
        reward_fn = self.task_spec.rewards[self.reward_mode]
        reward = dense if reward_fn is None else reward_fn(self.sim)
        fell = self.task_spec.fell
        terminated = bool(fell(self.sim)) if fell is not None else False
        truncated = self._t >= self.horizon and not terminated
        info = {"success": bool(inner["success"]), **goals}  # success: gymnasium-robotics' own per-step flag
        return self._observe(state), float(reward), terminated, truncated, info

    def close(self) -> None:
        super().close()
        self.sim.close()

    # --- state access (demos, replay) ------------------------------------------------------

    @property
    def proprio(self) -> np.ndarray:
        """The 24 hand-joint positions the policy sees (float32)."""
        return self.data.qpos[self.task_spec.sim.proprio].astype(np.float32)

    def get_env_state(self) -> dict[str, np.ndarray]:
        return self.sim.get_env_state()

    def set_env_state(self, state: dict[str, np.ndarray]) -> None:
        self.sim.set_env_state(state)

    def config(self) -> dict[str, Any]:
        """Everything that defines this env's observations and rewards, for run configs."""
        return {
            "task": self.task,
            "obs": self.obs_mode,
            "reward": self.reward_mode,
            "horizon": self.horizon,
            "frame_skip": self.sim.frame_skip,
            "background": self.background,
            "render": self.render_config.as_dict(),
        }

    def _observe(self, state: np.ndarray):
        if self.obs_mode == "state":
            return state
        return {**self.render_all(), "proprio": self.proprio, "state": state}
