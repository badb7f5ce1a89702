"""``hindex-rl``: demonstrations and (later) DAPG training from the shell."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def cmd_demos_render(args: argparse.Namespace) -> int:
    from . import demos
    from .plots import contact_sheet

    ds = demos.load(args.task, args.source, data_dir=args.data_dir)
    eps = demos.render_demos(
        ds, camera=args.camera, size=args.size, quality=args.quality, limit=args.episodes
    )
    meta = {
        "task": args.task,
        "source": args.source,
        "demo_file": str(ds.path),
        "demo_sha256": ds.sha256,
        "camera": args.camera or "default",
        "size": args.size,
        "quality": args.quality,
    }
    out = demos.save_videos(args.out, eps, meta)
    n_ok = sum(e.success for e in eps)
    print(
        f"wrote {out}: {len(eps)} episodes, {sum(len(e.actions) for e in eps)} steps, "
        f"{n_ok}/{len(eps)} meet the success rule on replay"
    )
    sheet = contact_sheet(
        [e.frames for e in eps[:4]],
        Path(out).with_suffix(".png"),
        labels=[f"{args.task} {args.source} #{i}" for i in range(min(4, len(eps)))],
    )
    print(f"wrote {sheet}")
    if args.mp4:
        for i, e in enumerate(eps):
            demos.write_mp4(Path(out).with_name(f"{Path(out).stem}_{i:03d}.mp4"), e.frames)
    return 0


def cmd_demos_generate(args: argparse.Namespace) -> int:
    from . import demos

    ds = demos.generate(
        args.task, args.episodes, noise=args.noise, seed=args.seed, keep_failures=args.keep_failures
    )
    out = demos.save_demos(ds, args.out)
    print(f"wrote {out}: {len(ds)} episodes kept of {int(ds.extra['attempts'])} attempts")
    return 0 if len(ds) == args.episodes else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hindex-rl", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demos", help="demonstrations: render videos, generate expert rollouts")
    dsub = d.add_subparsers(dest="demos_command", required=True)

    r = dsub.add_parser("render", help="replay demos and render the task camera to a video dataset")
    r.add_argument("--task", required=True, choices=["door", "hammer", "pen", "relocate"])
    r.add_argument("--source", default="expert", help="human | expert | PATH")
    r.add_argument("--out", required=True, help="output .npz (a .png contact sheet goes beside it)")
    r.add_argument("--camera", default=None)
    r.add_argument("--size", type=int, default=256)
    r.add_argument("--quality", default="auto", choices=["auto", "fast", "full"])
    r.add_argument("--episodes", type=int, default=None, help="only the first N demos")
    r.add_argument("--data-dir", default=None)
    r.add_argument("--mp4", action="store_true", help="also write one mp4 per episode")
    r.set_defaults(func=cmd_demos_render)

    g = dsub.add_parser("generate", help="expert-policy rollouts that meet the success rule")
    g.add_argument("--task", required=True, choices=["door", "hammer", "pen", "relocate"])
    g.add_argument("--episodes", type=int, default=25)
    g.add_argument("--noise", action=argparse.BooleanOptionalAction, default=True)
    g.add_argument("--seed", type=int, default=123)
    g.add_argument("--keep-failures", action="store_true")
    g.add_argument("--out", required=True)
    g.set_defaults(func=cmd_demos_generate)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hindex-rl`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
