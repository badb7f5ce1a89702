"""State sampling against the physics limit: a raw ``mj_step`` loop vs the library's sampler.

The raw row replays the very actions the library's sampler chose (same episodes, reset to the
same states), setting ``ctrl`` the way the Adroit env maps an action to controls and calling
``mujoco.mj_step(model, data, nstep=frame_skip)``: physics and nothing else, in as many processes
as the sampler has workers, on the same cores. The library rows are ``Sampler.sample`` as
training calls it (state observations, the paper's reward, a (256, 256) tanh policy drawing
exploration noise), after a warm-up round; ``per_step`` is the vector-env path every state run
took before the state rollout workers (one message per env step). Same machine, one run.

    python benchmarks/state_sampler.py --task door --episodes 80 --workers 1 2 --repeats 3
    python benchmarks/state_sampler.py --stem state_sampler_avx2   # the AVX2-only AMD machine
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

from hindex_rl.algos import GaussianMLPPolicy
from hindex_rl.envs.vector import default_context
from hindex_rl.features import CombinedFeatures, StateFeatures
from hindex_rl.sampler import Sampler
from hindex_rl.tasks import get_task


def raw_replay(task: str, episodes: list[tuple[int, np.ndarray]]) -> tuple[int, float]:
    """(steps, seconds) of the physics alone for ``episodes`` (seed, actions) in this process."""
    import mujoco

    from hindex_rl.envs import make

    torch.set_num_threads(1)
    env = make(task, "state")
    sim, model, data = env.sim, env.model, env.data
    steps, spent = 0, 0.0
    for seed, actions in episodes:
        env.reset(seed=seed)
        ctrl = sim.act_mean + np.clip(actions, -1.0, 1.0) * sim.act_rng  # the env's action -> ctrl map
        t0 = time.perf_counter()
        for c in ctrl:
            data.ctrl[:] = c
            mujoco.mj_step(model, data, nstep=sim.frame_skip)
        spent += time.perf_counter() - t0
        steps += len(ctrl)
    env.close()
    return steps, spent


def library(task: str, workers: int, episodes: int, per_step: bool, seed: int) -> tuple[dict, list]:
    spec = get_task(task)
    torch.manual_seed(seed)
    policy = GaussianMLPPolicy(spec.state_dim, spec.act_dim, (256, 256))
    features = CombinedFeatures({"state": StateFeatures(spec.state_dim)})
    sampler = Sampler(spec, features, workers=workers, per_step=per_step)
    noise = torch.Generator().manual_seed(seed + 1)
    try:
        sampler.sample(policy, list(range(10_000, 10_000 + episodes)), noise=noise)  # warm-up: workers, envs
        t0 = time.perf_counter()
        trajs, times = sampler.sample(policy, list(range(episodes)), noise=noise)
        wall = time.perf_counter() - t0
    finally:
        sampler.close()
    row = {
        "path": "library, per-step vector env" if per_step else "library, state rollout workers",
        "processes": workers,
        "steps": times.steps,
        "wall_s": round(wall, 3),
        "env_steps_per_s": round(times.steps / wall, 1),
        "policy_s": round(times.policy, 3),
        "env_s": round(times.env, 3),
    }
    return row, [(s, t.actions) for s, t in zip(range(episodes), trajs, strict=True)]


def raw(task: str, workers: int, episodes: list) -> dict:
    shares = [episodes[j::workers] for j in range(workers)]
    with mp.get_context(default_context()).Pool(workers) as pool:
        pool.starmap(raw_replay, [(task, s[:1]) for s in shares])  # warm-up: imports, model
        out = pool.starmap(raw_replay, [(task, s) for s in shares])
    steps = sum(s for s, _ in out)
    wall = max(t for _, t in out)
    return {"path": "raw mj_step loop (same actions)", "processes": workers, "steps": steps,
            "wall_s": round(wall, 3), "env_steps_per_s": round(steps / wall, 1)}  # fmt: skip


def env_step_alone(task: str, steps: int = 4000, repeats: int = 3) -> list[dict]:
    """One env in this process on the same random actions: raw ``mj_step`` against ``env.step``
    (the state observation, the paper's reward, the goal counts), interleaved ``repeats`` times;
    the medians, us per step: the env's own Python cost without lockstep or a policy."""
    import mujoco

    from hindex_rl.envs import make

    torch.set_num_threads(1)
    env = make(task, "state")
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *env.action_space.shape)).astype(np.float32)
    sim, model, data = env.sim, env.model, env.data

    def raw() -> None:
        for a in actions:
            data.ctrl[:] = sim.act_mean + np.clip(a, -1.0, 1.0) * sim.act_rng
            mujoco.mj_step(model, data, nstep=sim.frame_skip)

    def library() -> None:
        for a in actions:
            env.step(a)

    times: dict[str, list[float]] = {"raw mj_step (one env alone)": [], "env.step (one env alone)": []}
    for _ in range(repeats):
        for name, fn in zip(times, (raw, library), strict=True):
            env.reset(seed=0)
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / steps * 1e6)
    env.close()
    base = float(np.median(times["raw mj_step (one env alone)"]))
    return [
        {"task": task, "path": name, "processes": 1, "steps": steps, "us_per_step": round(float(np.median(t)), 1),
         "vs_raw_physics": round(base / float(np.median(t)), 3)}
        for name, t in times.items()
    ]  # fmt: skip


def lockstep_raw(task: str, envs: int = 40, steps: int = 100, repeats: int = 3) -> list[dict]:
    """Physics alone over ``envs`` MjData: each env's ``steps`` in turn (one episode at a time)
    against step t of every env before step t + 1 (lockstep, as the rollout workers must step
    them), the same random actions, interleaved ``repeats`` times (medians, us per step): what
    lockstep costs MuJoCo itself, with no Python between the steps."""
    import mujoco

    from hindex_rl.envs import make

    torch.set_num_threads(1)
    made = [make(task, "state") for _ in range(envs)]
    sim, model = made[0].sim, made[0].model
    rng = np.random.default_rng(0)
    ctrl = sim.act_mean + rng.uniform(-1, 1, (steps, envs, model.nu)) * sim.act_rng

    def one_at_a_time() -> None:
        for i, env in enumerate(made):
            for t in range(steps):
                env.data.ctrl[:] = ctrl[t, i]
                mujoco.mj_step(model, env.data, nstep=sim.frame_skip)

    def lockstep() -> None:
        for t in range(steps):
            for i, env in enumerate(made):
                env.data.ctrl[:] = ctrl[t, i]
                mujoco.mj_step(model, env.data, nstep=sim.frame_skip)

    names = (f"raw mj_step, {envs} envs one at a time", f"raw mj_step, {envs} envs in lockstep")
    times: dict[str, list[float]] = {n: [] for n in names}
    for _ in range(repeats):
        for name, fn in zip(names, (one_at_a_time, lockstep), strict=True):
            for i, env in enumerate(made):
                env.reset(seed=i)
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / (envs * steps) * 1e6)
    for env in made:
        env.close()
    base = float(np.median(times[names[0]]))
    return [
        {"task": task, "path": name, "processes": 1, "steps": envs * steps,
         "us_per_step": round(float(np.median(t)), 1), "vs_raw_physics": round(base / float(np.median(t)), 3)}
        for name, t in times.items()
    ]  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--task", default="door")
    ap.add_argument("--episodes", type=int, default=80)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=3, help="paired (library, raw) measurements per worker count")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--stem", default="state_sampler", help="results/<stem>.md and .csv (a run on another machine: its own stem)"
    )
    args = ap.parse_args()
    rows = env_step_alone(args.task) + lockstep_raw(args.task)
    for r in rows:
        print(r, flush=True)
    for w in args.workers:
        pairs = []
        for _ in range(args.repeats):  # library then raw, back to back: the machine's speed drifts
            fast, episodes = library(args.task, w, args.episodes, per_step=False, seed=args.seed)
            pairs.append((fast, raw(args.task, w, episodes)))
        pairs.sort(key=lambda p: p[0]["env_steps_per_s"] / p[1]["env_steps_per_s"])
        ratios = [f["env_steps_per_s"] / r["env_steps_per_s"] for f, r in pairs]
        mid = pairs[len(pairs) // 2]
        slow, _ = library(args.task, w, args.episodes, per_step=True, seed=args.seed)
        limit = mid[1]
        spread = f"{ratios[0]:.3f}-{ratios[-1]:.3f} over {len(ratios)} pairs"
        for r, note in ((limit, ""), (mid[0], spread), (slow, "")):
            r["vs_raw_physics"] = round(r["env_steps_per_s"] / limit["env_steps_per_s"], 3)
            rows.append({"task": args.task, **r, "paired_ratios": note})
            print(rows[-1], flush=True)
    write_results(
        args.stem,
        rows,
        f"State sampling vs raw physics ({args.task}, {args.episodes} episodes)",
        notes=[
            "raw: mj_step(nstep=frame_skip) on the actions the library sampler chose, same episodes and start states;"
            " wall = the slowest process's loop time.",
            "library: Sampler.sample (state, paper reward, (256, 256) tanh policy with exploration noise) after a"
            " warm-up round; per-step = the vector-env path state runs took before the rollout workers.",
            f"The rollout-worker row is the median of {args.repeats} (library, raw) pairs, each measured back to back"
            " (this shared machine's speed drifts by a quarter within minutes); paired_ratios gives their range,"
            " and the raw row shown is that pair's. The per-step row is one run against the same raw row.",
            "vs_raw_physics: env-steps/s over the raw row with the same number of processes.",
            "The first two rows: one env alone in one process, the same 4,000 random actions, raw mj_step and"
            " env.step interleaved 3 times (medians): the env's own Python cost, without lockstep or a policy.",
            "The next two: raw mj_step over 40 envs (100 random actions each), one env's steps at a time against"
            " lockstep (step t of every env before step t + 1), interleaved 3 times (medians): what lockstep costs"
            " MuJoCo itself (vs_raw_physics: against the one-at-a-time row).",
            "policy_s / env_s: summed over worker processes (the state rollout workers) or in the main process.",
        ],
    )


if __name__ == "__main__":
    main()
