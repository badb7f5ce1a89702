"""State-observation rollouts, whole rounds per worker process (the privileged-state fast path).

The pixel sampler steps its env workers through a vector env, one message per step, because
the encoder batches every worker's frame in the main process. State policies need no encoder,
and for them that per-step traffic, not physics, was the cost (door, 2 workers: 0.12x of the
physics limit). Here each worker process owns the envs of one round and runs whole rounds
itself: ``n`` episodes in lockstep, one batched policy forward per control step, the envs
stepped directly (no vector-env layers) and, where the suite allows (Adroit:
``AdroitEnv.step_batch``), their observations, rewards and goals computed for the whole batch at
once; the main process only hands out rounds and collects
trajectories. Rounds are the pixel sampler's rounds (the same episodes, batch sizes, noise
draws and policy code), so the trajectories are bit-for-bit those of the per-step path
(``tests/test_rl_training.py``) at a fraction of the cost (``benchmarks/results/state_sampler.md``).
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
import torch

from .algos.policy import GaussianMLPPolicy
from .allocator import keep_freed_memory
from .episodes import EpisodeBuffers, SampleTimes, Trajectory, draw_noise
from .tasks.spec import TaskSpec, get_task

Round = tuple[list[int], list[int | None]]
"""One lockstep batch's episode seeds and their noise generators' seeds (``None``: the mean action)."""


class StateRollouts:
    """``processes`` worker processes (none for 1: in this process) with envs of ``spec`` in
    state mode, each running whole batches of episodes in lockstep (see the module docstring)."""

    def __init__(self, spec: TaskSpec, processes: int, env_kwargs: dict | None = None) -> None:
        from .envs.vector import default_context

        self.spec, self.processes = spec, processes
        task: str | TaskSpec = spec.name if _registered(spec) else spec
        args = (task, dict(env_kwargs or {}))
        self._pool: ProcessPoolExecutor | None = None
        if processes > 1:
            ctx = mp.get_context(default_context())
            self._pool = ProcessPoolExecutor(processes, mp_context=ctx, initializer=_init_worker, initargs=args)
            # Each submit that finds no idle worker starts one: start them all now, not during a
            # timed (or an evaluation) call, and fail here if a worker cannot build its envs.
            for f in [self._pool.submit(_ready) for _ in range(processes)]:
                f.result()
        else:
            _init_worker(*args, threads=None)

    @property
    def in_background(self) -> bool:
        """Whether ``submit`` returns at once while worker processes roll out (more than one
        process); with one, the rounds run in this process when submitted."""
        return self._pool is not None

    def env_config(self) -> dict:
        """The env's own description (for config.json), from a worker's env."""
        if self._pool is None:
            return _env_config()
        return self._pool.submit(_env_config).result()

    def run(self, policy: GaussianMLPPolicy, rounds: list[Round]) -> tuple[list[list[Trajectory]], SampleTimes]:
        """Each batch's trajectories (in order) and the summed time split; batches are dealt to
        the workers in turn, one job per worker (the policy travels once)."""
        return self.submit(policy, rounds)()

    def submit(
        self, policy: GaussianMLPPolicy, rounds: list[Round]
    ) -> Callable[[], tuple[list[list[Trajectory]], SampleTimes]]:
        """``run``, started now: the worker processes roll out while this process goes on (the
        trainer fits its value baseline meanwhile); calling the result waits for them and returns
        what ``run`` returns. ``policy`` must not change before then. With no worker processes the
        rounds run here, now."""
        if self._pool is None:
            # one torch thread, as in a worker process: at these batch sizes a second thread only
            # spins beside MuJoCo (door, 40 episodes in this process: 500 -> 316 us per env step)
            threads = torch.get_num_threads()
            torch.set_num_threads(1)
            try:
                results = _run_rounds(policy, rounds)
            finally:
                torch.set_num_threads(threads)
            return lambda: _gather(results)
        k = min(self.processes, len(rounds))  # one job per process: the policy travels once
        futures = [self._pool.submit(_run_rounds, policy, rounds[j::k]) for j in range(k)]

        def collect() -> tuple[list[list[Trajectory]], SampleTimes]:
            results: list = [None] * len(rounds)
            for j, f in enumerate(futures):
                results[j::k] = f.result()
            return _gather(results)

        return collect

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        else:
            _close_worker()


def _gather(results: list[tuple[list[Trajectory], SampleTimes]]) -> tuple[list[list[Trajectory]], SampleTimes]:
    """Each round's trajectories, and the rounds' time splits summed."""
    times = SampleTimes()
    for _, t in results:
        times.add(t)
    return [trajs for trajs, _ in results], times


def _registered(spec: TaskSpec) -> bool:
    try:
        return get_task(spec.name) is spec
    except Exception:
        return False


# --- in the worker process -------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _init_worker(task: str | TaskSpec, env_kwargs: dict, threads: int | None = 1) -> None:
    if threads is not None:
        torch.set_num_threads(threads)  # one core per worker process
        keep_freed_memory()
        _exit_with_parent()
    _WORKER.update(spec=get_task(task), env_kwargs=env_kwargs, envs=[])
    _envs(1)


def _exit_with_parent() -> None:
    """End this worker when the process that started it dies (killed, even with SIGKILL): an idle
    pool worker would otherwise wait on its queue forever, holding its envs' memory."""
    parent = mp.parent_process()
    if parent is None:
        return

    def watch() -> None:
        mp.connection.wait([parent.sentinel])
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def _envs(n: int) -> list:
    """This worker's first ``n`` envs, built on first need and kept."""
    from .envs import make

    envs = _WORKER["envs"]
    while len(envs) < n:
        envs.append(make(_WORKER["spec"], "state", **_WORKER["env_kwargs"]))
    return envs[:n]


def _close_worker() -> None:
    for env in _WORKER.pop("envs", []):
        env.close()


def _ready() -> bool:
    return bool(_WORKER.get("envs"))


def _env_config() -> dict:
    return _WORKER["envs"][0].config()


def _run_rounds(policy: GaussianMLPPolicy, rounds: list[Round]) -> list[tuple[list[Trajectory], SampleTimes]]:
    return [_run_round(policy, seeds, draws) for seeds, draws in rounds]


def _run_round(
    policy: GaussianMLPPolicy, seeds: list[int], draws: list[int | None]
) -> tuple[list[Trajectory], SampleTimes]:
    """The episodes ``seeds`` in lockstep on this worker's envs: what ``Sampler._group`` records
    from a vector env, without the vector env."""
    spec, envs = _WORKER["spec"], _envs(len(seeds))
    times = SampleTimes()
    gens = [None if d is None else torch.Generator().manual_seed(int(d)) for d in draws]
    t0 = time.perf_counter()
    obs = [env.reset(seed=s)[0] for env, s in zip(envs, seeds, strict=False)]
    times.env += time.perf_counter() - t0
    buf = EpisodeBuffers(spec, len(seeds))
    step_batch = type(envs[0]).step_batch  # the suite's batched step (Adroit: one frame for all envs)
    while not buf.done.all():
        t0 = time.perf_counter()
        x = np.asarray(obs, np.float32)  # what StateFeatures makes of the batch
        t1 = time.perf_counter()
        act = policy.act(torch.from_numpy(x), draw_noise(gens, buf.done, spec.act_dim)).numpy().astype(np.float32)
        t2 = time.perf_counter()
        running = buf.running()
        # contact_forces=False: only the returned values are read, and none depends on them
        steps = step_batch([envs[i] for i in running], act[running], contact_forces=False)
        for i, (obs[i], rew, term, trunc, info) in zip(running, steps, strict=True):
            buf.record(i, x[i], act[i], rew, term, trunc, info)
        times.steps += len(running)
        times.features += t1 - t0
        times.policy += t2 - t1
        times.env += time.perf_counter() - t2
    return buf.trajectories(), times
