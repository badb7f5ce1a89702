"""``WarpVectorEnv``: ``num_envs`` worlds of an Adroit task as one gymnasium vector env.

The samplers step it exactly as they step ``make_vector``'s CPU vector env (``reset(seed=...)``,
``step(actions)``, gymnasium's next-step autoreset, batched ``info``), so nothing above the env
layer learns which simulator ran. One call steps every world with the task's frame skip,
computes the observations, rewards, goals and success flags of all of them with the task's own
functions (``WarpWorlds.frame``), and renders all of them from each camera in one pass.

Resets are the CPU env's: a template ``AdroitEnv`` (gymnasium-robotics' ``reset_model``, the
same random draws) produces each resetting world's state with that world's own generator,
seeded by ``reset(seed=...)`` as a CPU env's ``reset(seed=s)`` seeds it and advanced by its
later resets, and the state is written into that world only (``WarpWorlds.set_worlds``): a
world's initial states are the ones the CPU env of the same seed would start from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from hindex_repr.errors import ConfigError

from ...tasks.spec import get_task
from ..task_env import observation_space
from .worlds import WarpWorlds


class WarpVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` worlds of ``task`` on MuJoCo Warp (see the module docstring).

    ``obs="pixels"`` observations: ``pixels`` (and ``pixels/<camera>``) uint8 (N, H, W, 3) torch
    tensors on the worlds' device, ``proprio`` float32 (N, 24) and ``state`` float64 (N, dim) numpy;
    ``obs="state"``: the state array. The other keywords are ``make``'s for an Adroit task."""

    metadata: dict[str, Any] = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(self, task: Any, num_envs: int, obs: str = "pixels", *, device: str | None = None, **kwargs: Any):
        from ..adroit import AdroitEnv

        spec = get_task(task)
        if spec.suite != "adroit":
            raise ConfigError(
                f"--sim warp runs the Adroit tasks (door, hammer, pen, relocate); {spec.name} is a {spec.suite} task: "
                "use --sim mujoco"
            )
        if num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
        width, height = int(kwargs.get("width", 256)), int(kwargs.get("height", 256))
        # the template: resets, ids, action map and constants; it never renders
        self.template = AdroitEnv(spec, "state", **{k: v for k, v in kwargs.items() if k not in ("quality",)})
        self.spec_row, self.obs_mode = spec, obs
        self.reward_mode, self.horizon = self.template.reward_mode, self.template.horizon
        if self.reward_mode == "dense":
            raise ConfigError(
                "reward='dense' is gymnasium-robotics' own, computed inside its CPU step: use reward 'paper' or 'v0' "
                "with --sim warp"
            )
        self.cameras = self.template.cameras
        self.num_envs = int(num_envs)
        self.worlds = WarpWorlds(self.template, self.num_envs, device=device)
        self.renderer = None
        if obs == "pixels":
            from .render import WarpRenderer

            self.renderer = WarpRenderer(self.worlds, self.cameras, width, height)
        self.width, self.height = width, height
        self.single_action_space = self.template.action_space
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = observation_space(
            spec, obs, self.cameras, self.template.sim.observation_space, width, height
        )
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._gens: list[np.random.Generator | None] = [None] * self.num_envs
        self._t = np.zeros(self.num_envs, int)
        self._goal_steps = np.zeros(self.num_envs, int)
        self._alt_steps = {k: np.zeros(self.num_envs, int) for k in spec.alt_goals}
        self._autoreset = np.zeros(self.num_envs, bool)
        self._state = np.zeros((self.num_envs, spec.state_dim))

    # --- resets ------------------------------------------------------------------------------

    def _reset_worlds(self, worlds: Sequence[int], seeds: Sequence[int | None], options: dict | None) -> None:
        """Draw each world's initial state with its own generator on the template, then write them."""
        sim = self.template.sim
        states, observed = [], []
        for i, seed in zip(worlds, seeds, strict=True):
            if seed is None and self._gens[i] is not None:
                sim._np_random = self._gens[i]  # continue this world's stream, as its own CPU env would
            sim.reset(seed=seed, options=options)
            self._gens[i] = sim.np_random
            states.append(WarpWorlds.state_of(self.template.model, self.template.data))
            observed.append(self.spec_row.sim.observe(self.template.frame())[0])
        self.worlds.set_worlds(worlds, states)
        idx = list(worlds)
        self._state[idx] = np.asarray(observed)
        self._t[idx] = 0
        self._goal_steps[idx] = 0
        for counts in self._alt_steps.values():
            counts[idx] = 0
        self._autoreset[idx] = False

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """Reset every world: ``seed`` an int (world i gets ``seed + i``, as gymnasium's vector envs
        seed theirs), a list of one seed per world, or None (each world continues its stream)."""
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise ConfigError(f"reset got {len(seeds)} seeds for {self.num_envs} worlds")
        self._reset_worlds(range(self.num_envs), seeds, options)
        self.worlds.forward()
        info = {"goal_steps": self._goal_steps.copy()}
        info |= {f"goal_steps_{k}": v.copy() for k, v in self._alt_steps.items()}
        return self._observe(), info

    # --- stepping ----------------------------------------------------------------------------

    def step(self, actions: np.ndarray):
        """Every world one control step; worlds whose episode ended on the previous step are reset
        instead (gymnasium's next-step autoreset: reward 0, not terminated, not truncated)."""
        spec, n = self.spec_row, self.num_envs
        actions = np.asarray(actions, np.float64).reshape(n, -1)
        restart = np.flatnonzero(self._autoreset)
        self.worlds.step(actions)
        frame = self.worlds.frame()
        states = spec.sim.observe(frame)
        goals = np.asarray(spec.goal(frame), bool)
        alts = {name: np.asarray(fn(frame), bool) for name, (_, fn) in spec.alt_goals.items()}
        fell = np.asarray(spec.fell(frame), bool) if spec.fell is not None else np.zeros(n, bool)
        rewards = np.asarray(spec.rewards[self.reward_mode](frame), np.float64)
        success = np.asarray(spec.sim.gym_success(frame), bool)
        self._goal_steps += goals
        for name, reached in alts.items():
            self._alt_steps[name] += reached
        self._t += 1
        self._state[:] = states
        terminated = fell.copy()
        truncated = (self._t >= self.horizon) & ~terminated
        if len(restart):  # these worlds stepped from the end of their episode: start them anew
            self._reset_worlds(restart, [None] * len(restart), None)
            self.worlds.forward()
            rewards[restart], terminated[restart], truncated[restart] = 0.0, False, False
            goals[restart] = success[restart] = False
        self._autoreset = terminated | truncated
        info = {
            "success": success,
            "goal_achieved": goals,
            "goal_steps": self._goal_steps.copy(),
            "episode_success": np.array([spec.episode_success(int(g)) for g in self._goal_steps]),
            **{f"goal_steps_{k}": v.copy() for k, v in self._alt_steps.items()},
        }
        return self._observe(), rewards, terminated, truncated, info

    def _observe(self):
        if self.obs_mode == "state":
            return self._state.copy()
        return {**self.renderer.render(), "proprio": self.worlds.proprio(), "state": self._state.copy()}

    # --- what the samplers and records ask of a vector env ---------------------------------

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """``name`` of the envs, as gymnasium's vector envs answer it (only ``config`` is asked)."""
        if name != "config":
            raise AttributeError(f"WarpVectorEnv answers call('config') only, not {name!r}")
        return (self.config(),) * self.num_envs

    def config(self) -> dict[str, Any]:
        """What defines these worlds' observations and rewards (config.json's ``env``), as the CPU
        env's ``config()`` with the simulator and its device named."""
        import mujoco_warp

        from . import bit_deterministic

        return {
            "task": self.spec_row.name,
            "obs": self.obs_mode,
            "reward": self.reward_mode,
            "horizon": self.horizon,
            "frame_skip": self.worlds.frame_skip,
            "background": self.template.background,
            "sim": "warp",
            "warp": {
                "device": self.worlds.device,
                "worlds": self.num_envs,
                "mujoco_warp": getattr(mujoco_warp, "__version__", None),
                "bit_deterministic": bit_deterministic(self.worlds.device),
                "site_mirrors": len(self.worlds.mirrors),
            },
            "render": {
                "width": self.width,
                "height": self.height,
                "cameras": list(self.cameras),
                "quality": "raytrace",
                "renderer": "mujoco_warp",
            },
        }

    def close(self, **kwargs: Any) -> None:
        self.template.close()
