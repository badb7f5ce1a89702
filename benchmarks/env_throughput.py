"""Steps/s of the Adroit tasks: physics only, + rendering at 256 and 84, render quality, workers.

All rows come from one run on one machine, so the ratios compare like with like.

    python benchmarks/env_throughput.py [--tasks door hammer] [--steps 200]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

from hindex_rl.envs import make, make_vector
from hindex_rl.tasks import list_tasks


def steps_per_s(env, steps: int, vector: bool = False) -> float:
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    env.step(env.action_space.sample())  # warm-up (GL context creation)
    t = time.perf_counter()
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        _, _, term, trunc, _ = env.step(a)
        if not vector and (term or trunc):
            env.reset()
    n = steps * (env.num_envs if vector else 1)
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--tasks", nargs="+", default=list_tasks("adroit"))
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    rows = []
    for task in args.tasks:
        state = steps_per_s(make(task, obs="state"), args.steps * 5)
        configs = [
            ("state only", lambda t=task: make(t, obs="state"), False),
            ("pixels 256, fast", lambda t=task: make(t, width=256, height=256, quality="fast"), False),
            (
                "pixels 256, full quality",
                lambda t=task: make(t, width=256, height=256, quality="full"),
                False,
            ),
            ("pixels 84, fast", lambda t=task: make(t, width=84, height=84, quality="fast"), False),
            (
                "pixels 256, fast, 2 workers",
                lambda t=task: make_vector(t, 2, width=256, height=256, quality="fast"),
                True,
            ),
            (
                "pixels 84, fast, 2 workers",
                lambda t=task: make_vector(t, 2, width=84, height=84, quality="fast"),
                True,
            ),
        ]
        base_256 = None
        for label, build, vector in configs:
            env = build()
            n = args.steps * 5 if label == "state only" else args.steps
            if label.startswith("pixels 256, full"):
                n = max(20, args.steps // 5)
            sps = state if label == "state only" else steps_per_s(env, n, vector)
            env.close()
            if label == "pixels 256, fast":
                base_256 = sps
            rows.append(
                {
                    "task": task,
                    "config": label,
                    "steps_per_s": sps,
                    "vs_pixels256_fast": sps / base_256 if base_256 else float("nan"),
                }
            )
            print(rows[-1], flush=True)
    md = write_results(
        "env_throughput",
        rows,
        "Adroit environment throughput",
        notes=[
            "Random actions; one process unless '2 workers' (forkserver AsyncVectorEnv).",
            "'fast' = no shadow casting, no offscreen multisampling (the default on "
            "software GL); 'full quality' = the XMLs' 4096^2 shadow map and 8x MSAA.",
            "vs_pixels256_fast: ratio to the single-process 256 fast row, same run.",
        ],
    )
    print(f"wrote {md}")


if __name__ == "__main__":
    main()
