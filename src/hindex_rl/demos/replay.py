"""Open-loop replay of demonstrations, and the demo-video datasets stage 2 trains on.

A replay resets to a demo's initial state, steps its actions and (optionally) renders the
task camera. Observations o_0..o_T are stored, so action t was taken at frame t.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from hindex_repr.errors import DataError
from hindex_repr.videos import read_video_dataset, write_video_dataset

from ..tasks.spec import TaskSpec, get_task
from .sets import Demo, DemoSet

EPISODE_ARRAYS = ("frames", "actions", "proprio", "states", "rewards", "goal", "success")


@dataclass
class Episode:
    """One replayed or rolled-out episode (frames only when rendered)."""

    actions: np.ndarray
    rewards: np.ndarray
    goal: np.ndarray
    """Per step: the paper's goal rule held after the action."""
    states: np.ndarray
    proprio: np.ndarray
    frames: np.ndarray | None = None
    """The first camera's frames o_0..o_T (uint8), when rendered."""
    success: bool = False
    extra_views: dict[str, np.ndarray] = field(default_factory=dict)
    """Frames of the other cameras, keyed ``pixels/<camera>``, when several were rendered."""

    def views(self) -> dict[str, np.ndarray]:
        """Every camera's frames keyed as in pixel observations (``pixels``, ``pixels/<cam>``...)."""
        if self.frames is None:
            raise ValueError("this episode was not rendered")
        return {"pixels": self.frames, **self.extra_views}


def replay(
    task: str | TaskSpec,
    demo: Demo,
    *,
    render: bool = True,
    camera: str | None = None,
    cameras: tuple[str, ...] = (),
    size: int = 256,
    quality: str = "auto",
    env=None,
    env_kwargs: dict | None = None,
) -> Episode:
    """Replay ``demo`` open loop; frames from ``camera`` / ``cameras`` (default: the task's
    first) if ``render``; an ``env`` passed in renders its own cameras. ``env_kwargs`` go to
    ``make`` (a DexMV demo's ``scene``)."""
    from ..envs import make

    spec = get_task(task)
    own = env is None
    if env_kwargs is None:  # demos were collected, so are replayed, in the demo scene
        env_kwargs = spec.scene_kwargs("demos")
    if own:
        env = make(
            spec,
            obs="state",
            camera=camera,
            cameras=tuple(cameras) or None,
            width=size,
            height=size,
            quality=quality,
            max_episode_steps=max(len(demo), 1),
            **env_kwargs,
        )
    state, _ = env.reset(options={"initial_state_dict": demo.init_state})
    frames = [env.render_all()] if render else None
    states, proprio = [state], [env.proprio]
    rewards, goals = [], []
    for a in demo.actions:
        state, r, term, _, info = env.step(a)
        rewards.append(r)
        goals.append(info["goal_achieved"])
        states.append(state)
        proprio.append(env.proprio)
        if render:
            frames.append(env.render_all())
        if term:
            break
    if own:
        env.close()
    goal = np.asarray(goals, dtype=bool)
    return Episode(
        actions=np.asarray(demo.actions[: len(goal)]),
        rewards=np.asarray(rewards),
        goal=goal,
        states=np.asarray(states),
        proprio=np.asarray(proprio, dtype=np.float32),
        frames=np.asarray([f["pixels"] for f in frames], dtype=np.uint8) if render else None,
        success=spec.episode_success(int(goal.sum())),
        extra_views={
            k: np.asarray([f[k] for f in frames], dtype=np.uint8)
            for k in (frames[0] if render else {})
            if k != "pixels"
        },
    )


def render_demos(
    demos: DemoSet,
    *,
    camera: str | None = None,
    cameras: tuple[str, ...] = (),
    size: int = 256,
    quality: str = "auto",
    limit: int | None = None,
    progress: bool = True,
    env_kwargs: dict | None = None,
    on_demo: Callable[[int, int], None] | None = None,
) -> list[Episode]:
    """Replay and render every demo (or the first ``limit``) with one persistent renderer;
    ``env_kwargs`` go to ``make`` (a DexMV demo's ``scene``); ``on_demo(done, total)`` after each."""
    from ..envs import make

    chosen = demos.demos[:limit] if limit else demos.demos
    if not chosen:
        raise DataError(f"no demos to render in {demos.path or demos.source}")
    horizon = max(len(d) for d in chosen)
    if env_kwargs is None:
        env_kwargs = get_task(demos.task).scene_kwargs("demos")
    env = make(
        demos.task,
        obs="state",
        camera=camera,
        cameras=tuple(cameras) or None,
        width=size,
        height=size,
        quality=quality,
        max_episode_steps=horizon,
        **env_kwargs,
    )
    try:
        episodes = []
        for d in tqdm(chosen, desc=f"render {demos.task}", unit="demo", disable=not progress):
            episodes.append(replay(demos.task, d, env=env))
            if on_demo is not None:
                on_demo(len(episodes), len(chosen))
        return episodes
    finally:
        env.close()


def save_videos(path: str | os.PathLike[str], episodes: list[Episode], meta: dict) -> Path:
    """Write a demo-video dataset (``hindex_repr.io``'s format): frames, actions, proprio..."""
    if any(e.frames is None for e in episodes):
        raise ValueError("save_videos needs rendered episodes (replay with render=True)")
    arrays = [{k: np.asarray(getattr(e, k)) for k in EPISODE_ARRAYS} for e in episodes]
    return write_video_dataset(path, arrays, meta)


def load_videos(path: str | os.PathLike[str]) -> tuple[list[Episode], dict]:
    """Read a dataset written by ``save_videos``."""
    arrays, meta = read_video_dataset(path, keys=EPISODE_ARRAYS)
    eps = [Episode(**{k: (bool(a[k]) if k == "success" else a[k]) for k in EPISODE_ARRAYS}) for a in arrays]
    return eps, meta


def write_mp4(path: str | os.PathLike[str], frames: np.ndarray, fps: int = 25) -> Path:
    """An mp4 of one episode's frames, for viewing (needs the imageio-ffmpeg package)."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401
    except ImportError as exc:
        raise RuntimeError("writing mp4 needs `pip install imageio imageio-ffmpeg`") from exc
    imageio.mimwrite(str(path), list(frames), fps=fps, macro_block_size=1)
    return Path(path)
