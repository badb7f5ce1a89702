"""Adroit tasks from pixels or state, with the paper's cameras, rewards and success rules."""

from __future__ import annotations

import functools
from typing import Any, ClassVar, Literal

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from . import gl
from .cameras import CameraSpec, model_with_cameras
from .render import CameraRenderer, Quality, RenderConfig, apply_quality, resolve_quality
from .tasks import TaskSpec, episode_success, get_task

ObsMode = Literal["pixels", "state"]
RewardMode = Literal["paper", "v0", "dense"]


@functools.cache
def _camera_env_class(base: type) -> type:
    """``base`` (a gymnasium-robotics env) whose model is compiled with extra cameras."""

    class WithCameras(base):  # type: ignore[misc, valid-type]
        def __init__(self, extra_cameras: tuple[CameraSpec, ...], **kwargs: Any) -> None:
            self._extra_cameras = extra_cameras
            super().__init__(**kwargs)

        def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
            model = model_with_cameras(self.fullpath, self._extra_cameras)
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
            model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
            return model, mujoco.MjData(model)

    WithCameras.__name__ = WithCameras.__qualname__ = f"{base.__name__}WithCameras"
    return WithCameras


class AdroitEnv(gym.Env):
    """An Adroit task as the paper ran it.

    Observations: ``obs="state"`` gives gymnasium-robotics' state vector; ``obs="pixels"``
    gives ``{"pixels": uint8 (H, W, 3), "proprio": float32 (24,), "state": float64 vector}``.
    ``info`` carries ``goal_achieved`` (this step, the paper's rule), ``goal_steps`` (so far)
    and ``episode_success`` (goal held on more than 25 steps; pen: 20).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        task: str,
        obs: ObsMode = "pixels",
        *,
        camera: str | None = None,
        width: int = 256,
        height: int = 256,
        reward: RewardMode = "paper",
        quality: Quality = "auto",
        max_episode_steps: int | None = None,
        extra_cameras: tuple[CameraSpec, ...] = (),
        render_mode: str | None = None,
    ) -> None:
        self.spec_task: TaskSpec = get_task(task)
        if obs not in ("pixels", "state"):
            raise ValueError(f"obs must be 'pixels' or 'state', not {obs!r}")
        if reward not in ("paper", "v0", "dense"):
            raise ValueError(f"reward must be 'paper', 'v0' or 'dense', not {reward!r}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.task, self.obs_mode, self.reward_mode = task, obs, reward
        self.horizon = max_episode_steps or self.spec_task.horizon
        cls = _camera_env_class(self.spec_task.base_env)
        self.sim = cls(
            extra_cameras=self.spec_task.cameras + tuple(extra_cameras),
            reward_type="dense",
            width=width,
            height=height,
        )
        self.model, self.data = self.sim.model, self.sim.data
        camera = camera or self.spec_task.default_camera
        self.render_config = RenderConfig(
            width=width,
            height=height,
            camera=camera,
            quality=resolve_quality(quality),
            gl_backend=gl.backend_in_use(),
        )
        apply_quality(self.model, self.render_config.quality)
        self.renderer = CameraRenderer(self.model, camera, width, height)
        self.render_mode = render_mode
        self.action_space = self.sim.action_space
        state_space = self.sim.observation_space
        if obs == "state":
            self.observation_space = state_space
        else:
            self.observation_space = spaces.Dict(
                {
                    "pixels": spaces.Box(0, 255, (height, width, 3), np.uint8),
                    "proprio": spaces.Box(-np.inf, np.inf, (24,), np.float32),
                    "state": state_space,
                }
            )
        self._t = 0
        self._goal_steps = 0

    # --- gymnasium API -------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        state, info = self.sim.reset(seed=seed, options=options)
        self._t, self._goal_steps = 0, 0
        return self._observe(state), {**info, "goal_steps": 0}

    def step(self, action):
        state, dense, _, _, inner = self.sim.step(action)
        goal = bool(self.spec_task.goal(self.sim))
        self._goal_steps += goal
        self._t += 1
        if self.reward_mode == "paper":
            reward = self.spec_task.paper_reward(self.sim)
        elif self.reward_mode == "v0":
            reward = self.spec_task.v0_reward(self.sim)
        else:
            reward = dense
        fell = self.spec_task.fell
        terminated = bool(fell(self.sim)) if fell is not None else False
        truncated = self._t >= self.horizon and not terminated
        info = {
            "success": bool(inner["success"]),  # gymnasium-robotics' own per-step flag
            "goal_achieved": goal,
            "goal_steps": self._goal_steps,
            "episode_success": episode_success(self._goal_steps, self.spec_task),
        }
        return self._observe(state), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray:
        """The task camera's current frame, uint8 (H, W, 3)."""
        return self.renderer.render(self.data)

    def close(self) -> None:
        self.renderer.close()
        self.sim.close()

    # --- state access (demos, replay) ------------------------------------------------------

    @property
    def proprio(self) -> np.ndarray:
        """The 24 hand-joint positions the policy sees (float32)."""
        return self.data.qpos[self.spec_task.proprio].astype(np.float32)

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
            "render": self.render_config.as_dict(),
        }

    def _observe(self, state: np.ndarray):
        if self.obs_mode == "state":
            return state
        return {"pixels": self.render(), "proprio": self.proprio, "state": state}


def make(task: str, obs: ObsMode = "pixels", **kwargs: Any) -> AdroitEnv:
    """An Adroit task (``"door" | "hammer" | "pen" | "relocate"``) as the paper ran it.

    Keyword arguments: ``camera``, ``width``/``height`` (default 256), ``reward``
    (``"paper"``: H-InDex's; ``"v0"``: mj_envs v0 dense, the DAPG paper's; ``"dense"``:
    gymnasium-robotics' own), ``quality`` (``"auto"`` | ``"fast"`` | ``"full"``),
    ``max_episode_steps`` (default: the paper's horizon), ``extra_cameras``.
    """
    return AdroitEnv(task, obs, **kwargs)
