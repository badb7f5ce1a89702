"""Encoder inference backends side by side: torch fp32 / bf16 against OpenVINO and inductor fp32 / bf16.

Every encoder x backend x batch, in one run on one machine, with the drift of each backend's
features from torch fp32 on the same frames (relative L2). Random weights (speed does not depend
on their values). Writes ``benchmarks/results/backend_throughput.{csv,md}``.

    python benchmarks/backend_throughput.py                           # rrl, mvp, vc1; batch 1 2 8 16
    python benchmarks/backend_throughput.py --encoders rrl --batches 8
    python benchmarks/backend_throughput.py --encoders rrl --batches 16 --backends openvino_bf16 inductor_fp32 \
        inductor_bf16 --stem backend_throughput_inductor   # inductor compiles per batch size: a minute each

With ``--ema M`` (default 0.01, hammer's / relocate's momentum), the BatchNorm encoders also get
EMA-BN rows (every BN layer, and the release's stem only) at the largest batch: images/s, and the
drift of features and of the running statistics from the torch fp32 EMA path after
``--ema-batches`` batches of different frames (the statistics move on every batch).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import time_call, write_results

from hindex_repr import load_encoder
from hindex_repr.adapters import convert_to_ema_bn, ema_bn_layers
from hindex_repr.backends import accelerate

BACKENDS = ("torch_fp32", "torch_bf16", "openvino_fp32", "openvino_bf16", "inductor_fp32", "inductor_bf16")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--encoders", nargs="+", default=["rrl", "mvp", "vc1"])
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 2, 8, 16])
    ap.add_argument("--min-time", type=float, default=2.0, help="seconds per measurement")
    ap.add_argument("--ema", type=float, default=0.01, help="EMA-BN momentum of the EMA rows (0: none)")
    ap.add_argument("--ema-batches", type=int, default=8, help="batches before the EMA drift is measured")
    ap.add_argument("--stem", default="backend_throughput", help="results file name (e.g. one per CPU kind)")
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS[:4]), choices=BACKENDS,
                    help="torch_fp32 always runs (the reference); inductor_* compile per batch size")  # fmt: skip
    args = ap.parse_args()
    args.backends = ["torch_fp32", *[b for b in args.backends if b != "torch_fp32"]]
    rows = []
    for name in args.encoders:
        ref = load_encoder(name, weights=None)
        frames = torch.randint(0, 256, (max(args.batches), 256, 256, 3), dtype=torch.uint8,
                               generator=torch.Generator().manual_seed(0))  # fmt: skip
        for backend in args.backends:
            enc = load_encoder(name, weights=None)
            enc.load_state_dict(ref.state_dict())
            kind, precision = backend.split("_")
            if kind != "torch":
                accelerate(enc, kind, precision)  # type: ignore[arg-type]
            elif precision == "bf16":
                enc.to(torch.bfloat16)
            base = {}
            for b in args.batches:
                x = ref.preprocess(frames[:b])
                xin = x.to(torch.bfloat16) if kind == "torch" and precision == "bf16" else x
                with torch.inference_mode():
                    want, got = ref(x), enc(xin).float()
                drift = float((got - want).norm() / want.norm())

                def step(enc=enc, xin=xin) -> None:
                    with torch.inference_mode():
                        enc(xin)

                sec = time_call(step, min_time=args.min_time)
                base.setdefault(b, sec)
                rows.append({"encoder": name, "backend": backend, "batch": b, "images_per_s": b / sec,
                             "ms_per_batch": 1e3 * sec, "drift_vs_torch_fp32": drift})  # fmt: skip
                print(rows[-1], flush=True)
        if args.ema > 0 and any(isinstance(m, torch.nn.BatchNorm2d) for m in ref.modules()):
            rows += ema_rows(name, ref, frames[: max(args.batches)], args)
    fp32 = {(r["encoder"], r["batch"], r.get("ema_bn", "")): r["images_per_s"] for r in rows
            if r["backend"] == "torch_fp32"}  # fmt: skip
    for r in rows:
        r["speedup_vs_torch_fp32"] = r["images_per_s"] / fp32[(r["encoder"], r["batch"], r.get("ema_bn", ""))]
    md = write_results(
        args.stem,
        rows,
        "Encoder inference backends (random weights, one run)",
        notes=[
            "speedup_vs_torch_fp32: images/s over torch fp32's for the same encoder and batch, measured in this run.",
            "drift: relative L2 distance of the features from torch fp32's on the same 256x256 frames.",
            "torch_bf16 casts the encoder (TrainConfig.bf16); openvino_* is load_encoder(..., backend='openvino', "
            "precision=...) with OpenVINO's CPU plugin (INFERENCE_PRECISION_HINT f32 / bf16); inductor_* is "
            "load_encoder(..., backend='inductor'): torch.compile of an fp32 / bf16 channels-last copy (timed after "
            "its compile).",
            f"ema_bn rows: EMA-BN (m={args.ema:g}) statistics updated on every batch; speedup against torch fp32 "
            "with the same EMA-BN; drift_vs_torch_fp32 is the features' after "
            f"{args.ema_batches} batches, stats_drift the largest relative L2 distance of a layer's running mean "
            "or variance from torch fp32 EMA's then (openvino: the functional export, statistics in and out).",
        ],
    )
    print(f"wrote {md}")


def ema_rows(name: str, ref: torch.nn.Module, frames: torch.Tensor, args) -> list[dict]:
    """EMA-BN on each backend against torch fp32 EMA-BN: speed, feature and statistics drift."""
    b = len(frames)
    g = torch.Generator().manual_seed(1)
    stream = [torch.randint(0, 256, frames.shape, dtype=torch.uint8, generator=g) for _ in range(args.ema_batches)]
    out = []
    for scope in ("all", "stem"):
        encs = {}
        for backend in args.backends:
            enc = load_encoder(name, weights=None)
            enc.load_state_dict(ref.state_dict())
            convert_to_ema_bn(enc, args.ema, scope=scope)
            kind, precision = backend.split("_")
            if kind != "torch":
                accelerate(enc, kind, precision)  # type: ignore[arg-type]
            elif precision == "bf16":
                enc.to(torch.bfloat16)
            encs[backend] = enc
        feats = {}
        for backend, enc in encs.items():  # the same stream of batches through each
            for f in stream:
                x = enc.preprocess(f)
                with torch.inference_mode():
                    feats[backend] = enc(x.to(torch.bfloat16) if backend == "torch_bf16" else x).float()
        want, f0 = encs["torch_fp32"], feats["torch_fp32"]
        drift = {  # before timing: timing feeds each encoder a different number of batches
            backend: (
                float((feats[backend] - f0).norm() / f0.norm()),
                max(
                    float((q.float() - p).norm() / p.norm())
                    for a, c in zip(ema_bn_layers(want), ema_bn_layers(enc), strict=True)
                    for p, q in ((a.running_mean, c.running_mean), (a.running_var, c.running_var))
                ),
            )
            for backend, enc in encs.items()
        }
        for backend, enc in encs.items():
            x = ref.preprocess(frames)
            xin = x.to(torch.bfloat16) if backend == "torch_bf16" else x

            def step(enc=enc, xin=xin) -> None:
                with torch.inference_mode():
                    enc(xin)

            sec = time_call(step, min_time=args.min_time)
            layers = len(ema_bn_layers(enc))
            row = {"encoder": name, "backend": backend, "batch": b, "images_per_s": b / sec, "ms_per_batch": 1e3 * sec}
            row["drift_vs_torch_fp32"], row["stats_drift"] = drift[backend]
            row["ema_bn"] = f"m={args.ema:g}, {scope} ({layers} layers)"
            out.append(row)
            print(out[-1], flush=True)
    return out


if __name__ == "__main__":
    main()
