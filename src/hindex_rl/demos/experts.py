"""The hand_dapg expert policies (pickle-free npz) and rollouts generated with them.

H-InDex made its stage-2 training videos from noisy expert rollouts; ``generate`` does the
same and keeps only episodes that meet the paper's success rule.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from hindex_repr.io import atomic_write_bytes, hindex_home

from ..tasks.spec import TaskSpec, get_task
from .sets import Demo, DemoSet, DemosNotFoundError, data_dirs


def _dexmv_asset_roots() -> list[Path]:
    """The DexMV asset folders: the DexMV experts live there."""
    from ..envs.dexmv_assets import asset_roots  # mujoco: only for a DexMV task's expert

    return asset_roots()


def bundled_data_dir() -> Path:
    """The data shipped in the wheel: the four hand_dapg Adroit expert policies as pickle-free npz
    (``adroit-experts/``, Apache-2.0, licence file beside them), so expert demos can be generated
    on any machine, offline included."""
    from importlib import resources

    return Path(str(resources.files("hindex_rl") / "data"))


@dataclass(frozen=True)
class ExpertPolicy:
    """mjrl ``MLP``: tanh MLP with input/output shift-scale and a state-independent log-std."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    in_shift: np.ndarray
    in_scale: np.ndarray
    out_shift: np.ndarray
    out_scale: np.ndarray
    log_std: np.ndarray

    @classmethod
    def from_npz(cls, path: str | os.PathLike[str]) -> ExpertPolicy:
        """Read hand_dapg's layout (``W{i}``, ``b{i}``, ``n_layers``) or DexMV's (``fc{i}_weight``)."""
        with np.load(path, allow_pickle=False) as z:
            if "fc0_weight" in z.files:
                n = sum(1 for k in z.files if k.startswith("fc") and k.endswith("_weight"))
                w, b = [f"fc{i}_weight" for i in range(n)], [f"fc{i}_bias" for i in range(n)]
            else:
                n = int(z["n_layers"])
                w, b = [f"W{i}" for i in range(n)], [f"b{i}" for i in range(n)]
            return cls(
                weights=tuple(z[k] for k in w),
                biases=tuple(z[k] for k in b),
                in_shift=z["in_shift"],
                in_scale=z["in_scale"],
                out_shift=z["out_shift"],
                out_scale=z["out_scale"],
                log_std=z["log_std_val"],
            )

    @classmethod
    def for_task(cls, task: str | TaskSpec, data_dir: str | os.PathLike[str] | None = None) -> ExpertPolicy:
        """The bundled expert for ``task`` (its ``demos.expert_policy`` paths) from the data folders
        and, for suites with an asset folder (DexMV), from there."""
        spec = get_task(task)
        roots = data_dirs(data_dir) + (_dexmv_asset_roots() if spec.suite == "dexmv" else []) + [bundled_data_dir()]
        for d in roots:
            for rel in spec.demos.expert_policy:
                if (d / rel).is_file():
                    return cls.from_npz(d / rel)
        raise DemosNotFoundError(
            f"no expert policy for {spec.name} ({list(spec.demos.expert_policy)}) in {[str(d) for d in roots]}; "
            "set HINDEX_DATA_DIR to the folder holding it"
        )

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """Noise-free action for one observation (float32, as mjrl computes it)."""
        h = (np.asarray(obs, np.float32) - self.in_shift) / (self.in_scale + 1e-8)
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = np.tanh(h @ w.T + b)
        return (h @ self.weights[-1].T + self.biases[-1]) * self.out_scale + self.out_shift

    def act(self, obs: np.ndarray, rng: np.random.RandomState | None = None) -> np.ndarray:
        """Mean action plus Gaussian noise of the policy's std (``rng=None``: no noise)."""
        a = self.mean(obs)
        if rng is not None:
            a = a + np.exp(self.log_std) * rng.randn(*a.shape)
        return a


def generate(
    task: str | TaskSpec,
    episodes: int,
    *,
    noise: bool = True,
    seed: int = 123,
    keep_failures: bool = False,
    max_attempts: int | None = None,
    policy: ExpertPolicy | None = None,
    progress: bool = True,
    length: int | None = None,
    clip: bool = True,
    env_kwargs: dict | None = None,
) -> DemoSet:
    """Expert rollouts kept when they meet the paper's success rule (all of them with
    ``keep_failures``: the release's DexMV construction).

    The first reset uses ``seed``, later resets continue the env's RNG; action noise comes from
    ``np.random.RandomState(seed)``. Episodes last ``length`` steps (default the task's horizon).
    ``clip=False`` stores the noisy actions as drawn (the env clips what it applies), as the
    release stored its BC targets. Stops after ``episodes`` kept episodes (or ``max_attempts``,
    default 4x) and says how many attempts it took in ``extra``.
    """
    from ..envs import make

    spec = get_task(task)
    task = spec.name
    policy = policy or ExpertPolicy.for_task(task)
    steps = length or spec.horizon
    if env_kwargs is None:  # demos are collected in the demo scene, as the release did
        env_kwargs = spec.scene_kwargs("demos")
    env = make(spec, obs="state", max_episode_steps=steps, **env_kwargs)
    rng = np.random.RandomState(seed)
    kept: list[Demo] = []
    attempts, limit = 0, max_attempts or 4 * episodes
    bar = tqdm(total=episodes, desc=f"{task} expert rollouts", unit="ep", disable=not progress)
    while len(kept) < episodes and attempts < limit:
        obs, _ = env.reset(seed=seed if attempts == 0 else None)
        state = {k: np.array(v, copy=True) for k, v in env.get_env_state().items() if k in spec.demos.init_keys}
        obs_l, act_l, rew_l = [], [], []
        info: dict = {"goal_steps": 0}
        for _ in range(steps):
            a = policy.act(obs, rng if noise else None)
            a = np.clip(a, -1.0, 1.0) if clip else a
            obs_l.append(obs)
            act_l.append(a)
            obs, r, term, trunc, info = env.step(a)
            rew_l.append(r)
            if term or trunc:
                break
        attempts += 1
        if keep_failures or spec.episode_success(info["goal_steps"]):
            kept.append(Demo(state, np.asarray(obs_l), np.asarray(act_l), np.asarray(rew_l)))
            bar.update(1)
    bar.close()
    env.close()
    return DemoSet(
        task=task,
        source="expert-generated",
        demos=kept,
        extra={
            "attempts": np.array(attempts),
            "seed": np.array(seed),
            "noise": np.array(noise),
            "construction": np.array("filtered" if not keep_failures else "unfiltered"),
            "clipped": np.array(clip),
            "length": np.array(steps),
            **{f"env_{k}": np.array(v) for k, v in env_kwargs.items()},
        },
    )


def save_demos(demos: DemoSet, path: str | os.PathLike[str]) -> Path:
    """Write demos in the pickle-free npz layout ``load`` reads (compressed, atomic)."""
    import io

    arrays: dict[str, np.ndarray] = {
        "num_demos": np.array(len(demos)),
        "lengths": np.array([len(d) for d in demos]),
        "init_keys": np.array(list(demos[0].init_state) if len(demos) else []),
        "env_id": np.array(getattr(get_task(demos.task).sim, "gym_id", demos.task)),
        "kind": np.array(demos.source),
    }
    for k, v in demos.extra.items():
        arrays.setdefault(k, np.asarray(v))
    for i, d in enumerate(demos):
        arrays[f"obs_{i}"], arrays[f"act_{i}"], arrays[f"rew_{i}"] = d.observations, d.actions, d.rewards
        for k, v in d.init_state.items():
            arrays[f"{k}_{i}"] = v
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def generated_once(dst: Path, message: str, make: Callable[[], DemoSet]) -> Path:
    """``dst``, written by ``make()`` (a ``DemoSet``) if it does not exist yet, under a file lock so
    concurrent runs generate it once; the lock file goes afterwards (a later waiter finds ``dst``)."""

    from filelock import FileLock

    from hindex_repr.rundir import check_writable

    if not dst.is_file():
        check_writable(dst.parent, flag="$HINDEX_HOME")
    dst.parent.mkdir(parents=True, exist_ok=True)
    lock_path = Path(str(dst) + ".lock")
    with FileLock(str(lock_path)):
        if not dst.is_file():
            print(message, file=sys.stderr)
            save_demos(make(), dst)
    lock_path.unlink(missing_ok=True)
    return dst


def release_demos_path(spec: TaskSpec, seed: int, count: int, scene: str = "demos") -> Path:
    """Where ``release_demos_file`` keeps the release construction's demos (generated or not)."""
    suffix = "" if scene == "demos" else f"_{scene}"
    return hindex_home() / "data" / f"{spec.name}_expert_release_s{seed}_n{count}{suffix}.npz"


def expert_demos_path(spec: TaskSpec) -> Path:
    """Where ``expert_demos_file`` keeps the generated successful expert demos (generated or not)."""
    return hindex_home() / "data" / f"{spec.name}_expert_demos.npz"


def release_demos(
    spec: TaskSpec | str, seed: int, count: int, scene: str = "demos", *, policy: ExpertPolicy | None = None,
    progress: bool = True,
) -> DemoSet:
    """The release's demo construction: the first ``count`` noisy expert rollouts, unfiltered, the
    task's ``demo_length`` steps long (its horizon where it has none), seeded by ``seed`` (a run's
    seed), actions stored unclipped, collected in the DexMV ``scene``."""
    spec = get_task(spec)
    length = int(getattr(spec.sim, "demo_length", spec.horizon))
    return generate(spec, count, policy=policy or ExpertPolicy.for_task(spec), seed=seed, keep_failures=True,
                    length=length, clip=False, env_kwargs=spec.scene_kwargs(scene), progress=progress)  # fmt: skip


def release_demos_file(spec: TaskSpec, seed: int, count: int, scene: str = "demos") -> Path:
    """``$HINDEX_HOME/data/<task>_expert_release_s<seed>_n<count>[_<scene>].npz``: the release's
    demo construction (see ``load``), generated once."""
    policy = ExpertPolicy.for_task(spec)  # raises DemosNotFoundError naming where it looked
    length = int(getattr(spec.sim, "demo_length", spec.horizon))
    dst = release_demos_path(spec, seed, count, scene)

    def make() -> DemoSet:
        return release_demos(spec, seed, count, scene, policy=policy, progress=False)

    message = f"collecting {count} {spec.name} expert demos (seed {seed}, {length} steps) into {dst}"
    return generated_once(dst, message, make)


def expert_demos_file(spec: TaskSpec) -> Path | None:
    """``$HINDEX_HOME/data/<task>_expert_demos.npz``: the paper's number of noisy rollouts of the
    bundled expert that meet the success rule (seed 123, as ``hindex-rl demos generate``),
    generated once; ``None`` when the task's expert is not at hand."""
    try:
        policy = ExpertPolicy.for_task(spec)
    except DemosNotFoundError:
        return None
    n = spec.defaults.num_demos

    def make() -> DemoSet:
        ds = generate(spec, n, policy=policy, progress=False, env_kwargs=spec.scene_kwargs("demos"))
        if len(ds) < n:
            raise DemosNotFoundError(
                f"the {spec.name} expert met the success rule on {len(ds)} of {int(ds.extra['attempts'])} "
                f"attempts, fewer than the {n} demos needed; run `hindex-rl demos generate` with --keep-failures"
            )
        return ds

    dst = expert_demos_path(spec)
    return generated_once(dst, f"generating {n} {spec.name} expert demos into {dst} (once)", make)
