"""Does overlapping rendering with encoding pay on this machine? Env-steps/s of pixel sampling
with one group of async envs (encode, then step all) against two groups pipelined (group A's
frames are encoded while group B's workers step and render), same encoder and backend.

The issue behind it (visual RL at the machine's limit) expects the overlap to help once the
encoder is fast; on a 2-core CPU the env workers and the encoder share the same two cores, so
this measures whether there is idle time to fill. Writes ``benchmarks/results/pipeline_overlap.{csv,md}``.

    python benchmarks/pipeline_overlap.py [--steps 30] [--backend openvino] [--precision bf16]
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results


def measure(make_env, feat, groups: int, per_group: int, steps: int, act_dim: int) -> dict:
    import gymnasium as gym

    envs = [gym.vector.AsyncVectorEnv([make_env] * per_group, context="forkserver", shared_memory=True)
            for _ in range(groups)]  # fmt: skip
    obs = [e.reset(seed=list(range(10 * g, 10 * g + per_group)))[0] for g, e in enumerate(envs)]
    act = np.zeros((per_group, act_dim), np.float32)
    for o in obs:
        feat.encode_frames(o["pixels"])  # warm-up
    t0, encode, n = time.perf_counter(), 0.0, 0
    for e in envs:
        e.step_async(act)
    for _ in range(steps):
        for g, e in enumerate(envs):
            obs[g], *_ = e.step_wait()
            t1 = time.perf_counter()
            feat.encode_frames(obs[g]["pixels"])
            encode += time.perf_counter() - t1
            e.step_async(act)
            n += per_group
    for e in envs:
        e.step_wait()
    wall = time.perf_counter() - t0
    for e in envs:
        e.close()
    return {"groups": groups, "envs_per_group": per_group, "env_steps_per_s": n / wall, "encode_share": encode / wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--task", default="door")
    ap.add_argument("--encoder", default="rrl")
    ap.add_argument("--backend", default="openvino")
    ap.add_argument("--precision", default="bf16")
    ap.add_argument("--steps", type=int, default=30)
    args = ap.parse_args()
    from hindex_repr import load_encoder
    from hindex_rl.envs import make
    from hindex_rl.features import EncoderFeatures
    from hindex_rl.tasks import get_task

    enc = load_encoder(args.encoder, weights=None, backend=args.backend, precision=args.precision)
    feat = EncoderFeatures(enc)
    make_env = functools.partial(make, args.task, "pixels", width=256, height=256, quality="fast",
                                 max_episode_steps=10_000)  # fmt: skip
    act_dim = get_task(args.task).act_dim
    rows = []
    for groups, per in ((1, 2), (2, 1), (2, 2)):
        r = measure(make_env, feat, groups, per, args.steps, act_dim)
        rows.append({"layout": "one batch per step" if groups == 1 else "two groups pipelined", **r})
        print(rows[-1], flush=True)
    for r in rows:
        r["vs_one_group"] = r["env_steps_per_s"] / rows[0]["env_steps_per_s"]
    write_results(
        "pipeline_overlap",
        rows,
        f"Rendering/encoding overlap ({args.task}, {args.encoder}, {args.backend} {args.precision}, random weights)",
        notes=[
            "Zero actions, fast render quality, 256x256; every env runs in its own worker process.",
            "encode_share: the share of wall time the main process spent encoding (the rest it waited on envs).",
            "vs_one_group: env-steps/s over the first row's, same run.",
        ],
    )


if __name__ == "__main__":
    main()
