"""Images/s of every zoo encoder: batch size x precision/layout, and the cost of preprocessing.

Weights are random (throughput does not depend on their values); results go to
``benchmarks/results/encoder_throughput.{csv,md}``. Ratios compare modes measured in this
same run on this same machine.

    python benchmarks/encoder_throughput.py                 # all encoders, batch 1/16/64
    python benchmarks/encoder_throughput.py --encoders rrl vc1 --batches 16
"""

from __future__ import annotations

import argparse
import contextlib
import sys

import torch

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))
from common import time_call, write_results

from hindex_repr import list_encoders, load_encoder

MODES = ("fp32", "channels_last", "bf16_autocast", "bf16_cast")


def run_mode(enc, x: torch.Tensor, mode: str, min_time: float) -> float:
    """Seconds per forward pass of ``x`` in ``mode``."""
    model, inp, ctx = enc, x, contextlib.nullcontext
    if mode != "fp32":
        model = enc.to(memory_format=torch.channels_last)
        inp = x.contiguous(memory_format=torch.channels_last)
    if mode == "bf16_autocast":
        dev = x.device.type

        def ctx():
            return torch.autocast(dev, dtype=torch.bfloat16)

    if mode == "bf16_cast":
        model = enc.to(torch.bfloat16)
        inp = inp.to(torch.bfloat16)

    def step() -> None:
        with torch.inference_mode(), ctx():
            model(inp)

    try:
        return time_call(step, min_time=min_time)
    finally:
        enc.to(torch.float32).to(memory_format=torch.contiguous_format)


def preprocess_overhead(enc, name: str, min_time: float) -> dict:
    """Share of encode() time spent in preprocessing: uint8 256x256 frames, fp32, batch 16.

    Preprocess and forward are timed separately and alternately, so both see the same load.
    """
    frames = torch.randint(0, 256, (16, 256, 256, 3), dtype=torch.uint8)
    ready = enc.preprocess(frames)

    def fwd() -> None:
        with torch.inference_mode():
            enc(ready)

    t_pre = t_fwd = 0.0
    for _ in range(3):
        t_pre += time_call(lambda: enc.preprocess(frames), min_time=min_time / 3)
        t_fwd += time_call(fwd, min_time=min_time / 3)
    return {
        "encoder": name,
        "batch": 16,
        "mode": "preprocess share of encode()",
        "images_per_s": 16 / ((t_pre + t_fwd) / 3),
        "ms_per_batch": 1e3 * (t_pre + t_fwd) / 3,
        "speedup_vs_fp32": t_pre / (t_pre + t_fwd),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--encoders", nargs="+", default=list_encoders())
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 16, 64])
    ap.add_argument("--modes", nargs="+", default=list(MODES), choices=MODES)
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds per measurement")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()

    rows = []
    for name in args.encoders:
        enc = load_encoder(name, weights=None, device=args.device)
        for b in args.batches:
            x = enc.preprocess(torch.randint(0, 256, (b, 256, 256, 3), dtype=torch.uint8))
            base = None
            for mode in args.modes:
                sec = run_mode(enc, x, mode, args.min_time)
                base = base or sec
                rows.append(
                    {
                        "encoder": name,
                        "batch": b,
                        "mode": mode,
                        "images_per_s": b / sec,
                        "ms_per_batch": 1e3 * sec,
                        "speedup_vs_fp32": base / sec,
                    }
                )
                print(rows[-1], flush=True)
        rows.append(preprocess_overhead(enc, name, args.min_time))
        print(rows[-1], flush=True)

    md = write_results(
        "encoder_throughput",
        rows,
        "Encoder throughput (random weights)",
        notes=[
            "speedup_vs_fp32: ratio to the fp32 row of the same encoder and batch, same run.",
            "encode(...) row: speedup_vs_fp32 is forward_time / encode_time, i.e. 1 - preprocessing "
            "overhead (>= 0.9 means preprocessing costs <= 10%).",
            "bf16 rows change numerics; they are options, never defaults.",
        ],
    )
    print(f"wrote {md}")


if __name__ == "__main__":
    main()
