"""MuJoCo Warp against MuJoCo C on the four Adroit tasks: replay, task maths on the same states, frames.

For each task (``hindex_rl.envs.warp.parity``): (a) the simulation check's 50-step action sequence
replayed on both simulators from the same reset, max |Δ state| over the first 20 steps and over all
50, with the verdict; (b) the observation, every reward and every goal/success flag computed from a
Warp world set to each CPU state, against the CPU's own; (c) each camera's ray-traced frame against
the OpenGL frame of the same states at the task's resolution: mean |Δ| (0..1) and SSIM. Writes
``results/warp_parity.{csv,md}``, ``warp_parity_frames.png`` (OpenGL | MuJoCo Warp | |Δ| x4) and
``warp_parity_replay.png`` (|Δ state| per step).

    python benchmarks/warp_parity.py                       # all four, 256x256 and 128x128
    python benchmarks/warp_parity.py --tasks door --sizes 64
"""

from __future__ import annotations

import argparse
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, write_results

import hindex_rl  # noqa: F401  (before mujoco: the import-order guard)
from hindex_rl.envs.warp import device_name, parity


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["door", "hammer", "pen", "relocate"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[256, 128], help="frame sizes (first: the figure's)")
    ap.add_argument("--states", type=int, default=10, help="replay steps whose frames are compared (plus the reset)")
    ap.add_argument("--stem", default="warp_parity")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, curves, pictures = [], {}, {}
    for task in args.tasks:
        t0 = time.perf_counter()
        rep = parity.replay(task)
        states = rep.pop("per_step")
        curves[task] = rep.pop("per_step_qpos")
        row = {
            "task": task,
            f"replay_qpos_first{parity.REPLAY_EXACT_STEPS}": rep["max_abs_qpos_diff_first"],
            "replay_qpos_first20": max(curves[task][:20]),
            "replay_qpos_50": rep["max_abs_qpos_diff"],
            "replay_state_obs_50": max(states),
            "replay_verdict": rep["verdict"],
            "maths_max_abs_diff": rep["maths_max_abs_diff"],
            "flags_agree": rep["maths_flags_agree"],
        }
        for size in args.sizes:
            fr = parity.frames(task, size=size, steps=args.states)
            if size == args.sizes[0]:
                pictures[task] = fr["last"]
            for cam, c in fr["cameras"].items():
                rows.append({**row, "camera": cam, "size": size, "frame_mean_abs_diff": c["mean_abs_diff"],
                             "ssim": c["ssim"], "frame_verdict": c["verdict"]})  # fmt: skip
        print(f"{task}: {time.perf_counter() - t0:.0f} s", flush=True)

    versions = ", ".join(f"{p} {metadata.version(p)}" for p in ("mujoco", "mujoco-warp", "warp-lang"))
    notes = [
        f"Warp device: {device_name()}; {versions}; replay tolerances {parity.REPLAY_EXACT:g} over the first "
        f"{parity.REPLAY_EXACT_STEPS} steps and {parity.REPLAY_CLOSE:g} over all 50, task maths "
        f"{parity.MATHS_CLOSE:g}, frame SSIM >= {parity.FRAME_SSIM_CLOSE}.",
        "Replay: the simulation check's AR(1) action walk (50 steps) from reset seed 0; the verdict on max |Δ qpos|, "
        "the state observation's max |Δ| beside it (velocities, hammer's touch sensor). The simulators agree to "
        "float32 rounding until the first contact, then MuJoCo Warp's float32 contact solve parts them "
        "(warp_parity_replay.png).",
        "Task maths: the Warp world set to each CPU state (qpos, qvel and the reset's model rows, then forward): "
        "observation and every reward against the CPU's, and whether every goal and success flag agrees.",
        f"Frames: OpenGL (fast quality: no shadows) and the ray tracer on the same {args.states + 1} states, "
        "per camera; mean |Δ| on a 0..1 scale.",
    ]
    write_results(args.stem, rows, "MuJoCo Warp against MuJoCo C: replay, task maths, frames", notes)

    cams = [(t, c) for t, p in pictures.items() for c in p]
    fig, axes = plt.subplots(len(cams), 3, figsize=(7.5, 2.6 * len(cams)), squeeze=False)
    for ax_row, (task, cam) in zip(axes, cams, strict=True):
        gl, rt = pictures[task][cam]
        diff = np.clip(np.abs(gl.astype(np.int16) - rt.astype(np.int16)) * 4, 0, 255).astype(np.uint8)
        for ax, img, title in zip(ax_row, (gl, rt, diff), ("OpenGL (MuJoCo C)", "MuJoCo Warp ray tracer", "|Δ| x4"),
                                  strict=True):  # fmt: skip
            ax.imshow(img)
            ax.set_title(f"{task} / {cam}: {title}", fontsize=8)
            ax.axis("off")
    fig.suptitle(f"Same state, two renderers ({args.sizes[0]}², after {args.states} replay steps)", fontsize=10)
    fig.tight_layout()
    fig.savefig(RESULTS / f"{args.stem}_frames.png", dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for task, c in curves.items():
        ax.semilogy(np.arange(1, len(c) + 1), np.maximum(c, 1e-9), label=task)
    ax.axhline(parity.REPLAY_CLOSE, color="k", ls="--", lw=0.8, label=f"tolerance {parity.REPLAY_CLOSE:g}")
    ax.hlines(parity.REPLAY_EXACT, 1, parity.REPLAY_EXACT_STEPS, color="r", lw=2,
              label=f"first {parity.REPLAY_EXACT_STEPS} steps: {parity.REPLAY_EXACT:g}")  # fmt: skip
    ax.set_xlabel("control step of the replay (seed 0, simcheck actions)")
    ax.set_ylabel("max |Δ qpos|, Warp vs MuJoCo C")
    ax.set_title(f"MuJoCo Warp ({device_name()}) against MuJoCo C: replay", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / f"{args.stem}_replay.png", dpi=100)
    plt.close(fig)
    print(f"wrote {RESULTS / args.stem}.md")


if __name__ == "__main__":
    main()
