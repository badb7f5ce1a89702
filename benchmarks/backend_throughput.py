"""Encoder inference backends side by side: torch fp32 / bf16 against OpenVINO fp32 / bf16.

Every encoder x backend x batch, in one run on one machine, with the drift of each backend's
features from torch fp32 on the same frames (relative L2). Random weights (speed does not depend
on their values). Writes ``benchmarks/results/backend_throughput.{csv,md}``.

    python benchmarks/backend_throughput.py                           # rrl, mvp, vc1; batch 1 2 8 16
    python benchmarks/backend_throughput.py --encoders rrl --batches 8
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import time_call, write_results

from hindex_repr import load_encoder
from hindex_repr.backends import accelerate

BACKENDS = ("torch_fp32", "torch_bf16", "openvino_fp32", "openvino_bf16")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--encoders", nargs="+", default=["rrl", "mvp", "vc1"])
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 2, 8, 16])
    ap.add_argument("--min-time", type=float, default=2.0, help="seconds per measurement")
    args = ap.parse_args()
    rows = []
    for name in args.encoders:
        ref = load_encoder(name, weights=None)
        frames = torch.randint(0, 256, (max(args.batches), 256, 256, 3), dtype=torch.uint8,
                               generator=torch.Generator().manual_seed(0))  # fmt: skip
        for backend in BACKENDS:
            enc = load_encoder(name, weights=None)
            enc.load_state_dict(ref.state_dict())
            kind, precision = backend.split("_")
            if kind == "openvino":
                accelerate(enc, "openvino", precision)  # type: ignore[arg-type]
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
    fp32 = {(r["encoder"], r["batch"]): r["images_per_s"] for r in rows if r["backend"] == "torch_fp32"}
    for r in rows:
        r["speedup_vs_torch_fp32"] = r["images_per_s"] / fp32[(r["encoder"], r["batch"])]
    md = write_results(
        "backend_throughput",
        rows,
        "Encoder inference backends (random weights, one run)",
        notes=[
            "speedup_vs_torch_fp32: images/s over torch fp32's for the same encoder and batch, measured in this run.",
            "drift: relative L2 distance of the features from torch fp32's on the same 256x256 frames.",
            "torch_bf16 casts the encoder (TrainConfig.bf16); openvino_* is load_encoder(..., backend='openvino', "
            "precision=...) with OpenVINO's CPU plugin (INFERENCE_PRECISION_HINT f32 / bf16).",
        ],
    )
    print(f"wrote {md}")


if __name__ == "__main__":
    main()
