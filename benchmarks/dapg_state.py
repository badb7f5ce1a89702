"""State-based DAPG against the published result: door from the 25 hand_dapg human demos.

The DAPG paper solves door (~100% success). Reports BC-only success and the first iteration
reaching >= 90% eval success, per task, into ``benchmarks/results/dapg_state.{csv,md}``; each
run's metrics.csv and learning curve stay under ``benchmarks/results/runs/``.

    python benchmarks/dapg_state.py --tasks door --iterations 60 --workers 2
    python benchmarks/dapg_state.py --tasks door --resume     # continue interrupted runs
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, write_results

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("HINDEX_DATA_DIR", str(REPO.parent / "shared" / "data"))

from hindex_repr.rundir import read_metrics  # noqa: E402
from hindex_rl.config import TrainConfig  # noqa: E402
from hindex_rl.trainer import train  # noqa: E402


def demo_source(task: str) -> str:
    """The human demos where a file of them is at hand, else the expert rollouts (offline here)."""
    from hindex_rl.demos.dataset import find_file
    from hindex_rl.tasks import get_task

    return "human" if find_file(list(get_task(task).demos.files["human"])) else "expert"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["door"])
    ap.add_argument("--iterations", type=int, default=None, help="default: the paper's per task")
    ap.add_argument("--trajectories", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument(
        "--reward",
        default="v0",
        choices=["paper", "v0", "dense"],
        help="v0 = the DAPG paper's dense reward (default); paper = H-InDex's",
    )
    args = ap.parse_args()
    rows = []
    for task in args.tasks:
        out = RESULTS / "runs" / f"dapg_state_{task}_{args.reward}_s{args.seed}"
        cfg = TrainConfig(
            task=task,
            obs="state",
            seed=args.seed,
            demos=demo_source(task),
            workers=args.workers,
            iterations=args.iterations,
            trajectories=args.trajectories,
            reward=args.reward,
        )
        train(cfg, out, mode="resume" if args.resume or (out / "checkpoint.safetensors").is_file() else "new")
        m = read_metrics(out / "metrics.csv")
        first90 = next((int(r["iteration"]) for r in m if r["eval_success"] >= 0.9), None)
        rows.append(
            {
                "task": task,
                "demos": f"{cfg.demos} (25)",
                "reward": args.reward,
                "seed": args.seed,
                "bc_only_success": m[0]["eval_success"],
                "final_success": m[-1]["eval_success"],
                "best_success": max(r["eval_success"] for r in m),
                "first_iteration_>=90%": first90 if first90 is not None else "not reached",
                "iterations_run": int(m[-1]["iteration"]),
                "env_steps": int(m[-1]["env_steps"]),
                "wall_min": m[-1]["wall_s"] / 60,
            }
        )
        shutil.copy(out / "learning_curve.png", RESULTS / f"dapg_state_{task}_{args.reward}.png")
        print(rows[-1], flush=True)
    write_results(
        "dapg_state",
        rows,
        "State-based DAPG (H-InDex run settings, the DAPG paper's v0 reward)",
        notes=[
            "Eval: 25 episodes, mean action, fixed seeds; success = goal on > 25 steps (pen 20).",
            "hammer/pen/relocate use expert-policy rollouts as demos: the human demos for those "
            "tasks are not available offline here.",
            "reward v0 = mj_envs v0 dense reward, the one the DAPG paper trained with (the H-InDex door "
            "reward has no reach term; from this BC policy it gave no learning signal).",
            "Demo observations are replayed in the env, as the released code does; the paper's trajectories "
            "per iteration (door, hammer 100; pen, relocate 200), 2 workers, paper DAPG constants.",
            "iterations_run: where the run was stopped (it continues with --resume).",
        ],
    )


if __name__ == "__main__":
    main()
