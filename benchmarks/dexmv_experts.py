"""How well the nine bundled DexMV experts solve their tasks on this MuJoCo, and a demo video per task.

For each task and each of its scenes (pour and place-inside have two: ``demos``, tank 0.08 / mug
1.5, where the release collected demos, and ``rl``, tank 0.12 / mug 1.7, where it ran RL and
evaluation; relocate has one): the noise-free expert on 20 seeded resets at the paper's RL
horizon (100 steps) and at 200 steps (the release's demo episode_length), scored with the
paper's rule (goal on >= 10 steps), and the noisy expert at 100 steps (the share of rollouts the
``filtered`` demo construction keeps). Writes
``benchmarks/results/dexmv_experts.{csv,md}`` and a contact sheet of one kept noisy-expert demo
per task (a row each) to ``docs/assets/dexmv_demos.png``. Needs the assets: ``HINDEX_DATA_DIR`` (default
``../shared/data``, holding ``dexmv/``) or ``HINDEX_DEXMV_ASSETS``.

    python benchmarks/dexmv_experts.py [--seeds 20] [--tasks pour relocate_mug]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HINDEX_DATA_DIR", str(REPO.parent / "shared" / "data"))

from hindex_rl import demos  # noqa: E402
from hindex_rl.demos.experts import ExpertPolicy  # noqa: E402
from hindex_rl.envs import make  # noqa: E402
from hindex_rl.plots import contact_sheet  # noqa: E402
from hindex_rl.tasks import get_task, list_tasks  # noqa: E402


def rollouts(task: str, seeds: int, horizon: int, noise: bool, scene: str) -> tuple[float, float, float]:
    """(success rate, mean return, mean final goal measurement) over seeds 0..seeds-1."""
    env = make(task, obs="state", max_episode_steps=horizon, scene=scene)
    policy = ExpertPolicy.for_task(task)
    wins, rets, final = [], [], []
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        rng = np.random.RandomState(seed) if noise else None
        ret, done = 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(np.clip(policy.act(obs, rng), -1.0, 1.0))
            ret, done = ret + r, term or trunc
        wins.append(info["episode_success"])
        rets.append(ret)
        final.append(info["goal_measurement"])
    env.close()
    return float(np.mean(wins)), float(np.mean(rets)), float(np.mean(final))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--tasks", nargs="+", default=list_tasks("dexmv"))
    args = ap.parse_args()
    rows, sheets = [], []
    for task in args.tasks:
        geo = get_task(task).sim.geometry
        scenes = (
            ["demos", "rl"] if geo["demos"] != dataclasses.replace(geo["rl"], source=geo["demos"].source) else ["demos"]
        )
        for scene in scenes:
            t0 = time.perf_counter()
            s100, r100, m100 = rollouts(task, args.seeds, 100, noise=False, scene=scene)
            s200, _, _ = rollouts(task, args.seeds, 200, noise=False, scene=scene)
            noisy, _, _ = rollouts(task, args.seeds, 100, noise=True, scene=scene)
            g = geo[scene]
            rows.append(
                {
                    "task": task,
                    "scene": scene if len(scenes) > 1 else "demos = rl",
                    "geometry": f"tank {g.tank_height:g}"
                    if task == "pour"
                    else f"mug {g.mug_scale:g}"
                    if task == "place_inside"
                    else "–",
                    "success_T100": s100,
                    "success_T200": s200,
                    "noisy_success_T100": noisy,
                    "return_T100": r100,
                    "final_measurement_T100": m100,
                    "goal": get_task(task).success.describe(),
                    "wall_s": time.perf_counter() - t0,
                }
            )
            print(rows[-1], flush=True)
        ds = demos.generate(task, 1, seed=0, progress=False)
        sheets.append(demos.render_demos(ds, size=128, progress=False)[0].views()["pixels"])
    contact_sheet(sheets, REPO / "docs" / "assets" / "dexmv_demos.png", labels=list(args.tasks))
    write_results(
        "dexmv_experts",
        rows,
        "The bundled DexMV experts on MuJoCo 4 (noise-free unless noted)",
        notes=[
            f"{args.seeds} seeded resets per cell (seeds 0..{args.seeds - 1}); success = the paper's rule "
            "(goal on >= 10 steps; relocate <= 0.1 m, pour >= 30% water, place-inside xy <= 0.1 m).",
            "T100: the paper's RL episodes; T200: the release's demo episode_length. noisy: mean + exp(log_std) * "
            "N(0, I), the rollouts demos are made of.",
            "scene: demos = the release's make_env (stage3_RL/rrl/utils.py:32,34), where demos were collected; rl = "
            "its sampler's do_rollout env (mjrl/samplers/core.py:50,52), where every RL trajectory and evaluation "
            "episode ran. Only pour (tank height) and place-inside (mug scale) differ.",
            "final_measurement: the goal measurement at the last step (distance in m, or water fraction for pour).",
        ],
    )


if __name__ == "__main__":
    main()
