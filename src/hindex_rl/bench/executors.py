"""Where a sweep's trials run: this machine (in order, or a process pool) or a Ray cluster.

Both hand each trial to the same function and get the same outcome dicts back; results land as
run folders under the sweep's ``--out``, which with Ray must be storage every node can reach.
No scheduler of our own: ``concurrent.futures`` locally, Ray's tasks beyond one machine.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

Job = dict[str, Any]
Outcome = dict[str, Any]


def run_local(
    jobs: list[Job],
    fn: Callable[[Job], Outcome],
    on_done: Callable[[Outcome], None],
    *,
    parallel: int = 1,
    on_start: Callable[[Job], None] | None = None,
) -> None:
    """Run ``fn`` on every job: in this process one after another (``parallel=1``), else in a
    pool of ``parallel`` processes (forkserver: GL contexts and fork do not mix)."""
    if parallel <= 1:
        for job in jobs:
            if on_start:
                on_start(job)
            on_done(fn(job))
        return
    ctx = mp.get_context("forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn")
    with ProcessPoolExecutor(max_workers=parallel, mp_context=ctx) as pool:
        futures = {pool.submit(fn, job): job for job in jobs}
        for fut in as_completed(futures):
            on_done(fut.result())


def run_ray(
    jobs: list[Job],
    fn: Callable[[Job], Outcome],
    on_done: Callable[[Outcome], None],
    *,
    address: str | None = None,
    cpus: float = 1.0,
    gpus: float = 0.0,
) -> None:
    """Run ``fn`` on every job as a Ray task asking for ``cpus``/``gpus``, on the cluster at
    ``address`` (or ``$RAY_ADDRESS``), else on a Ray instance started here for this sweep."""
    try:
        import ray
    except ImportError:
        from hindex_repr.errors import ConfigError

        raise ConfigError("the ray backend needs Ray: pip install 'hindex-dex[ray]'") from None
    address = address or os.environ.get("RAY_ADDRESS")
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(
            address=address,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
            runtime_env={
                "env_vars": {k: v for k, v in os.environ.items() if k.startswith(("HINDEX_", "HF_", "MUJOCO_"))}
            },
        )
    try:
        remote = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(fn)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            on_done(ray.get(ready[0]))
    finally:
        if started_here:
            ray.shutdown()
