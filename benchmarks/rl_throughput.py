"""Env-steps/s of pixel DAPG sampling: the library's sampler vs a loop like the released code's.

(a) reference: one env, gymnasium's own ``render()`` every step (the XMLs' full quality, as
    mujoco-py rendered), one frame preprocessed and encoded at batch 1 in fp32, policy at batch 1.
(b) batched: W workers, persistent fast renderer, all workers' frames encoded in one batch.
(c) pipelined: W workers in G groups (``Sampler(groups=G)``, ``--env-groups``): one group's
    frames are encoded while the other groups' workers step and render.
Each of (b), (c) x backend {torch, openvino} x precision {fp32, bf16}; plus EMA-BN rows (the
momentum of hammer / relocate, every BN layer or the release's stem only) on the fast path.
Same encoder (random weights: speed does not depend on them), same machine, one run.

    python benchmarks/rl_throughput.py --encoder rrl --steps 40
    python benchmarks/rl_throughput.py --layouts 8:1 8:2 --backends torch   # a machine with cores to spare
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results

from hindex_repr import load_encoder
from hindex_repr.backends import openvino_available
from hindex_rl.algos import GaussianMLPPolicy
from hindex_rl.envs.adroit import _camera_env_class, _sim_class
from hindex_rl.features import CombinedFeatures, EncoderFeatures, ProprioFeatures
from hindex_rl.sampler import Sampler
from hindex_rl.tasks import get_task


def reference_loop(task: str, encoder_name: str, steps: int) -> dict:
    spec = get_task(task)
    sim = _camera_env_class(_sim_class(spec.sim.env_class))(
        extra_cameras=spec.extra_cameras,
        reward_type="dense",
        render_mode="rgb_array",
        width=256,
        height=256,
        camera_name=spec.cameras[0],
    )
    enc = load_encoder(encoder_name, weights=None)
    policy = GaussianMLPPolicy(enc.feature_dim + 24, spec.act_dim)
    sim.reset(seed=0)
    sim.render()  # warm-up: GL context
    t_render = t_enc = t_pol = t_env = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        frame = sim.render()
        t1 = time.perf_counter()
        with torch.no_grad():
            f = enc(enc.preprocess(frame.copy()))
        t2 = time.perf_counter()
        x = torch.cat([f, torch.from_numpy(sim.data.qpos[spec.sim.proprio].astype(np.float32))[None]], 1)
        a = policy.act(x, torch.randn(1, spec.act_dim)).numpy()[0]
        t3 = time.perf_counter()
        sim.step(a)
        t4 = time.perf_counter()
        t_render, t_enc, t_pol, t_env = t_render + t1 - t0, t_enc + t2 - t1, t_pol + t3 - t2, t_env + t4 - t3
    sim.close()
    total = t_render + t_enc + t_pol + t_env
    return {
        "pipeline": "reference (render() + batch-1 fp32 encode)",
        "workers": 1,
        "groups": 1,
        "backend": "torch",
        "dtype": "fp32",
        "env_steps_per_s": steps / total,
        "render_and_physics_s": t_render + t_env,
        "encode_s": t_enc,
        "policy_s": t_pol,
        "steps": steps,
    }


def batched(
    task: str,
    encoder_name: str,
    steps: int,
    workers: int,
    dtype: torch.dtype,
    backend: str = "torch",
    *,
    groups: int = 1,
    momentum: float = 0.0,
    scope: str = "all",
) -> dict:
    spec = get_task(task)
    precision = "bf16" if dtype == torch.bfloat16 else "fp32"
    enc = load_encoder(
        encoder_name, weights=None, backend=backend, precision=precision, momentum=momentum, ema_scope=scope
    )
    pixels = EncoderFeatures(enc)
    feats = CombinedFeatures({"pixels": pixels, "proprio": ProprioFeatures(spec.proprio_dim)})
    policy = GaussianMLPPolicy(feats.features_dim, spec.act_dim)
    sampler = Sampler(
        spec,
        feats,
        workers=workers,
        groups=groups,
        env_kwargs={"width": 256, "height": 256, "quality": "fast", "max_episode_steps": steps},
    )
    sampler.sample(policy, list(range(workers)), noise=torch.Generator().manual_seed(0))  # warm-up
    t0 = time.perf_counter()
    _, times = sampler.sample(policy, list(range(100, 100 + workers)), noise=torch.Generator().manual_seed(1))
    wall = time.perf_counter() - t0
    sampler.close()
    frames = np.random.default_rng(0).integers(0, 256, (workers // groups, 256, 256, 3), dtype=np.uint8)
    pixels.encode_frames(frames)  # warm
    t1 = time.perf_counter()
    for _ in range(5):
        pixels.encode_frames(frames)
    encoder_only = 5 * len(frames) / (time.perf_counter() - t1)
    return {
        "pipeline": "batched" if groups == 1 else "pipelined",
        "workers": workers,
        "groups": groups,
        "backend": enc.backend_info()["backend"],
        "dtype": str(dtype).replace("torch.", ""),
        "ema_bn": f"m={momentum:g}, {scope}" if momentum > 0 else "",
        "env_steps_per_s": times.steps / wall,
        "env_wait_s": times.env,
        "encode_s": times.features,
        "policy_s": times.policy,
        "encode_share": times.features / wall,
        "steps": times.steps,
        "encoder_only_frames_per_s": encoder_only,
        "closeness_to_limit": times.steps / wall / encoder_only,
    }


def bf16_drift(encoder_name: str) -> float:
    """Mean relative L2 difference of bf16 vs fp32 features of the same network on the same frames."""
    import copy

    frames = np.random.default_rng(0).integers(0, 256, (8, 256, 256, 3), dtype=np.uint8)
    enc = load_encoder(encoder_name, weights=None)
    twin = copy.deepcopy(enc).to(torch.bfloat16)
    f32 = EncoderFeatures(enc).encode_frames(frames).numpy()
    f16 = EncoderFeatures(twin).encode_frames(frames).numpy()
    return float(np.mean(np.linalg.norm(f16 - f32, axis=1) / np.linalg.norm(f32, axis=1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--task", default="door")
    ap.add_argument("--encoder", default="rrl")
    ap.add_argument("--steps", type=int, default=40, help="env steps per worker")
    ap.add_argument("--layouts", nargs="+", default=["2:1", "4:1", "2:2", "4:2"], help="WORKERS:GROUPS (1: batched)")
    ap.add_argument("--backends", nargs="+", default=["torch", "openvino"], choices=["torch", "openvino"])
    ap.add_argument("--ema", type=float, default=0.01, help="EMA-BN momentum of the EMA rows (0: none)")
    args = ap.parse_args()
    layouts = [tuple(int(v) for v in lay.split(":")) for lay in args.layouts]
    torch.manual_seed(0)
    ref = reference_loop(args.task, args.encoder, args.steps)
    rows = [ref]
    backends = [b for b in args.backends if b == "torch" or openvino_available()]
    for backend in backends:
        for dtype in (torch.float32, torch.bfloat16):
            for workers, groups in layouts:
                rows.append(batched(args.task, args.encoder, args.steps, workers, dtype, backend, groups=groups))
                print(rows[-1], flush=True)
    if args.ema > 0:
        fast = backends[-1]
        for scope in ("all", "stem"):
            for backend in dict.fromkeys(["torch", fast]):
                w, g = layouts[0]
                r = batched(args.task, args.encoder, args.steps, w, torch.bfloat16, backend, groups=g,
                            momentum=args.ema, scope=scope)  # fmt: skip
                rows.append(r)
                print(r, flush=True)
    for r in rows:
        r["speedup_vs_reference"] = r["env_steps_per_s"] / ref["env_steps_per_s"]
        same = [b for b in rows[1:] if b["groups"] == 1 and not b["ema_bn"] and r is not ref
                and (b["backend"], b["dtype"], b["workers"]) == (r["backend"], r["dtype"], r["workers"])]  # fmt: skip
        r["vs_batched_same_workers"] = r["env_steps_per_s"] / same[0]["env_steps_per_s"] if same else ""
    drift = bf16_drift(args.encoder)
    md = write_results(
        "rl_throughput",
        rows,
        f"Pixel DAPG sampling throughput ({args.task}, {args.encoder}, random weights)",
        notes=[
            f"bf16 feature drift vs fp32 (torch cast, mean relative L2, same frames): {drift:.4f}",
            "speedup_vs_reference: ratio of env-steps/s to the reference row of this run.",
            "vs_batched_same_workers: ratio to the batched (1 group) row with the same backend, dtype and workers.",
            "Times are totals over the measured steps (seconds); env_wait_s is the time the main process waited "
            "on env workers (pipelined: only what encoding did not hide).",
            "encode_share: encode_s over the wall time of sampling.",
            "closeness_to_limit: end-to-end env-steps/s over the encoder-only frames/s of the same backend at the "
            "same batch (workers / groups frames; 1.0: the env, renderer and policy cost nothing).",
            "backend openvino: load_encoder(..., backend='openvino'); bfloat16 there is OpenVINO's bf16 inference "
            "precision (the torch copy stays fp32). EMA rows: EMA-BN statistics updated on every batch, on the "
            "backend named (functional export for openvino).",
        ],
    )
    print(f"wrote {md}")


if __name__ == "__main__":
    main()
