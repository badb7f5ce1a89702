"""Open-loop replay of demonstrations, and the demo-video datasets stage 2 trains on.

A replay resets to a demo's initial state, steps its actions and (optionally) renders the
task camera. Observations o_0..o_T are stored, so action t was taken at frame t.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from hindex_repr.serialization import atomic_write_bytes

from ..envs.adroit import make
from ..envs.tasks import episode_success, get_task
from .dataset import Demo, DemoSet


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
    success: bool = False


def replay(
    task: str,
    demo: Demo,
    *,
    render: bool = True,
    camera: str | None = None,
    size: int = 256,
    quality: str = "auto",
    env=None,
) -> Episode:
    """Replay ``demo`` open loop; frames from ``camera`` (default: the task's) if ``render``."""
    spec = get_task(task)
    own = env is None
    if own:
        env = make(
            task,
            obs="state",
            camera=camera,
            width=size,
            height=size,
            quality=quality,
            max_episode_steps=max(len(demo), 1),
        )
    state, _ = env.reset(options={"initial_state_dict": demo.init_state})
    frames = [env.render()] if render else None
    states, proprio = [state], [env.proprio]
    rewards, goals = [], []
    for a in demo.actions:
        state, r, term, _, info = env.step(a)
        rewards.append(r)
        goals.append(info["goal_achieved"])
        states.append(state)
        proprio.append(env.proprio)
        if render:
            frames.append(env.render())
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
        frames=np.asarray(frames, dtype=np.uint8) if render else None,
        success=episode_success(int(goal.sum()), spec),
    )


def render_demos(
    demos: DemoSet,
    *,
    camera: str | None = None,
    size: int = 256,
    quality: str = "auto",
    limit: int | None = None,
    progress: bool = True,
) -> list[Episode]:
    """Replay and render every demo (or the first ``limit``) with one persistent renderer."""
    chosen = demos.demos[:limit] if limit else demos.demos
    horizon = max(len(d) for d in chosen)
    env = make(
        demos.task,
        obs="state",
        camera=camera,
        width=size,
        height=size,
        quality=quality,
        max_episode_steps=horizon,
    )
    try:
        return [
            replay(demos.task, d, env=env)
            for d in tqdm(chosen, desc=f"render {demos.task}", unit="demo", disable=not progress)
        ]
    finally:
        env.close()


def save_videos(path: str | os.PathLike[str], episodes: list[Episode], meta: dict) -> Path:
    """Write a demo-video dataset as one compressed npz (atomic): frames, actions, proprio..."""
    arrays: dict[str, np.ndarray] = {
        "num_episodes": np.array(len(episodes)),
        "success": np.array([e.success for e in episodes]),
        "meta": np.array(json.dumps(meta, sort_keys=True)),
    }
    for i, e in enumerate(episodes):
        if e.frames is None:
            raise ValueError("save_videos needs rendered episodes (replay with render=True)")
        arrays.update(
            {
                f"frames_{i}": e.frames,
                f"actions_{i}": e.actions,
                f"proprio_{i}": e.proprio,
                f"states_{i}": e.states,
                f"rewards_{i}": e.rewards,
                f"goal_{i}": e.goal,
            }
        )
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def load_videos(path: str | os.PathLike[str]) -> tuple[list[Episode], dict]:
    """Read a dataset written by ``save_videos``."""
    with np.load(path, allow_pickle=False) as z:
        if "num_episodes" not in z.files:
            raise ValueError(f"{path} is not a hindex demo-video file (no 'num_episodes')")
        eps = [
            Episode(
                actions=z[f"actions_{i}"],
                rewards=z[f"rewards_{i}"],
                goal=z[f"goal_{i}"],
                states=z[f"states_{i}"],
                proprio=z[f"proprio_{i}"],
                frames=z[f"frames_{i}"],
                success=bool(z["success"][i]),
            )
            for i in range(int(z["num_episodes"]))
        ]
        meta = json.loads(str(z["meta"]))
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
