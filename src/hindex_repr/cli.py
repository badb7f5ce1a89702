"""``hindex-repr``: list, inspect, convert and run zoo encoders from the shell."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np


def _weights_arg(value: str) -> str | None:
    return None if value in ("random", "none", "None") else value


def cmd_list(args: argparse.Namespace) -> int:
    from .registry import registry_view

    rows = [(n, e.cfg.architecture, e.cfg.feature_dim, e.cfg.license) for n, e in registry_view().items()]
    width = max(len(r[0]) for r in rows)
    for name, arch, dim, lic in rows:
        print(f"{name:<{width}}  {dim:>5}  {arch:<30}  {lic}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from .registry import get_entry

    entry = get_entry(args.name)
    trunk = entry.build(entry.cfg)
    info = asdict(entry.cfg)
    info["parameters"] = sum(p.numel() for p in trunk.parameters())
    print(json.dumps(info, indent=2))
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from .registry import get_entry
    from .weights import save_converted, strict_load, weights_from_file

    entry = get_entry(args.name)
    src = Path(args.src)
    loaded = weights_from_file(entry, src)
    trunk = entry.build(entry.cfg)
    strict_load(trunk, loaded.state_dict, what=str(src))
    dst = save_converted(entry.cfg, trunk.state_dict(), Path(args.dst), loaded.sha256, src.name)
    print(f"wrote {dst} ({dst.stat().st_size / 1e6:.1f} MB, source sha256 {loaded.sha256})")
    return 0


def cmd_embed(args: argparse.Namespace) -> int:
    import torch
    from PIL import Image
    from tqdm.auto import tqdm

    from .load import load_encoder

    paths = [Path(p) for p in args.images]
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise SystemExit(f"error: image files not found: {missing[:5]}")
    enc = load_encoder(args.name, weights=_weights_arg(args.weights), device=args.device)
    if not enc.pretrained:
        print(f"warning: {args.name} has RANDOM WEIGHTS; features are not meaningful", file=sys.stderr)
    feats = []
    with torch.inference_mode(), tqdm(total=len(paths), unit="img", desc="embed") as bar:
        for i in range(0, len(paths), args.batch_size):
            chunk = paths[i : i + args.batch_size]
            x = torch.cat([enc.preprocess(np.asarray(Image.open(p).convert("RGB"))) for p in chunk])
            feats.append(enc(x).cpu().numpy())
            bar.update(len(chunk))
    out = np.concatenate(feats)
    np.save(args.out, out)
    print(f"wrote {args.out}: {out.shape[0]} x {out.shape[1]} float32 features ({enc!r})")
    return 0


def cmd_adapter_from_checkpoint(args: argparse.Namespace) -> int:
    from .adapters.diff import adapter_from_checkpoint

    path, diff = adapter_from_checkpoint(args.base, args.stage2, args.out, task=args.task)
    print(diff.summary())
    print(f"wrote {path} ({path.stat().st_size:,} bytes)")
    return 0 if diff.only_bn_affine_params_changed or not args.strict else 3


def cmd_adapt(args: argparse.Namespace) -> int:
    from .adapt import AdaptConfig, Stage2Trainer, bn_shift_report

    if args.report:
        rows, png = bn_shift_report(args.report)
        print(f"{'layer':<24} {'mean |dgamma|':>14} {'mean |dbeta|':>13} {'rel |dgamma|':>13}")
        for r in rows:
            print(f"{r['layer']:<24} {r['gamma_shift']:>14.3g} {r['beta_shift']:>13.3g} {r['gamma_rel']:>13.3g}")
        print(f"wrote {png}")
        return 0
    if not args.videos or not args.out:
        raise SystemExit("error: adapt needs --videos and --out (or --report RUN)")
    cfg = AdaptConfig(
        videos=args.videos,
        encoder=args.encoder,
        weights=args.weights,
        task=args.task,
        iters=args.iters,
        batch_size=args.batch_size,
        lr=args.lr,
        perceptual=args.perceptual,
        checkpoint_every=args.checkpoint_every,
        seed=args.seed,
        device=args.device,
        channels_last=args.channels_last,
        bf16=args.bf16,
    )
    trainer = Stage2Trainer(cfg, args.out)
    if not trainer.encoder.pretrained:
        print(f"warning: adapting a RANDOM-WEIGHT {args.encoder} trunk (weights=random)", file=sys.stderr)
    adapter = trainer.run(resume=args.resume)
    print(f"wrote {adapter} ({adapter.stat().st_size:,} bytes), {Path(args.out) / 'loss.png'}, keypoint images")
    return 0


def cmd_adapter_push(args: argparse.Namespace) -> int:
    from .adapters.hub import push_adapter

    print(push_adapter(args.folder, args.repo_id, private=args.private))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hindex-repr", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    sub.add_parser("list", help="list zoo encoders").set_defaults(func=cmd_list)

    s = sub.add_parser("info", help="configuration, parameter count and license of an encoder")
    s.add_argument("name")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("convert", help="upstream checkpoint -> hindex safetensors")
    s.add_argument("name")
    s.add_argument("src")
    s.add_argument("dst")
    s.set_defaults(func=cmd_convert)

    s = sub.add_parser(
        "adapter-from-checkpoint",
        help="stage-2 checkpoint -> BN adapter over its stage-1 base; reports what differed",
    )
    s.add_argument("base", help="stage-1 file (frankmocap_hand layout or hindex safetensors)")
    s.add_argument("stage2", help="H-InDex stage-2 {task}.pth")
    s.add_argument("out", help="adapter .safetensors path, or a folder (hub layout)")
    s.add_argument("--task", default=None)
    s.add_argument("--strict", action="store_true", help="exit 3 if any non-BatchNorm tensor differs")
    s.set_defaults(func=cmd_adapter_from_checkpoint)

    s = sub.add_parser("adapt", help="stage 2: keypoint adaptation of the trunk's BN affine parameters")
    s.add_argument("--encoder", default="frankmocap_hand")
    s.add_argument("--videos", help="demo-video .npz, .mp4, or a folder of frame folders")
    s.add_argument("--task", default=None)
    s.add_argument("--iters", type=int, default=100_000)
    s.add_argument("--out", help="run folder; the adapter lands at OUT/adapter.safetensors")
    s.add_argument("--weights", default="official", help="official | random | PATH")
    s.add_argument("--perceptual", default="vgg16", choices=["vgg16", "pixel"])
    s.add_argument("--batch-size", type=int, default=8)
    s.add_argument("--lr", type=float, default=1e-4)
    s.add_argument("--checkpoint-every", type=int, default=1000)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--device", default=None)
    s.add_argument("--channels-last", action="store_true")
    s.add_argument("--bf16", action="store_true", help="bfloat16 autocast")
    s.add_argument("--resume", action="store_true")
    s.add_argument("--report", default=None, metavar="RUN", help="print/plot the per-layer BN shift of a run")
    s.set_defaults(func=cmd_adapt)

    s = sub.add_parser("adapter-push", help="upload an adapter folder to the Hugging Face hub")
    s.add_argument("folder")
    s.add_argument("repo_id")
    s.add_argument("--private", action="store_true")
    s.set_defaults(func=cmd_adapter_push)

    s = sub.add_parser("embed", help="encode image files into a .npy feature matrix")
    s.add_argument("name")
    s.add_argument("images", nargs="+")
    s.add_argument("--out", required=True, help="output .npy path")
    s.add_argument("--weights", default="official", help="official | random | PATH")
    s.add_argument("--batch-size", type=int, default=32)
    s.add_argument("--device", default=None)
    s.set_defaults(func=cmd_embed)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hindex-repr`` command."""
    from .errors import HindexError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (HindexError, FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
