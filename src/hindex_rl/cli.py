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
    eps = demos.render_demos(ds, camera=args.camera, size=args.size, quality=args.quality, limit=args.episodes)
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

    ds = demos.generate(args.task, args.episodes, noise=args.noise, seed=args.seed, keep_failures=args.keep_failures)
    out = demos.save_demos(ds, args.out)
    print(f"wrote {out}: {len(ds)} episodes kept of {int(ds.extra['attempts'])} attempts")
    return 0 if len(ds) == args.episodes else 1


def _train_config(args: argparse.Namespace):
    from .config import TrainConfig

    return TrainConfig(
        task=args.task,
        obs=args.obs,
        seed=args.seed,
        iterations=args.iterations,
        trajectories=args.trajectories,
        eval_episodes=args.eval_episodes,
        demos=args.demos,
        weights=args.weights,
        adapter=args.adapter,
        momentum=args.momentum,
        workers=args.workers,
        camera=args.camera,
        size=args.size,
        render_quality=args.quality,
        device=args.device,
        bf16=args.bf16,
        step_size=args.step_size,
    )


def cmd_train(args: argparse.Namespace, *, bc_only: bool = False) -> int:
    from .run import train

    metrics = train(_train_config(args), args.out, resume=args.resume, bc_only=bc_only)
    print(f"wrote {metrics} and {Path(args.out) / 'learning_curve.png'}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import json

    from .config import TrainConfig
    from .run import Trainer

    run = Path(args.ckpt)
    ckpt = run / "checkpoint.safetensors" if run.is_dir() else run
    cfg = TrainConfig.from_json(json.loads(ckpt.with_suffix(".json").read_text())["config"])
    out = Path(args.out or ckpt.parent / "eval")
    trainer = Trainer(cfg, out, progress=False, load_demos=False)
    trainer.restore(ckpt)
    ret, succ = trainer.evaluate(args.episodes)
    print(
        f"{cfg.task} ({cfg.obs}) iteration {trainer.iteration}: eval return {ret:.2f}, "
        f"success {succ:.2f} over {args.episodes or cfg.eval_episodes} episodes"
    )
    if args.mp4:
        from . import demos
        from .envs import make

        env = make(cfg.task, obs="pixels", camera=cfg.camera, width=cfg.size, height=cfg.size)
        obs, _ = env.reset(seed=cfg.eval_seed)
        frames, done = [obs["pixels"]], False
        import torch

        with trainer.features.paused():
            while not done:
                a = trainer.policy.act(torch.from_numpy(trainer.features(obs if cfg.obs != "state" else obs["state"])))
                obs, _, term, trunc, _ = env.step(a.numpy()[0])
                frames.append(obs["pixels"])
                done = term or trunc
        demos.write_mp4(args.mp4, frames)
        print(f"wrote {args.mp4}")
    trainer.sampler.close()
    return 0


def _add_train_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--task", required=True, choices=["door", "hammer", "pen", "relocate"])
    s.add_argument("--obs", default="state", help="state | encoder:<name> (e.g. encoder:hindex)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="run folder (metrics.csv, config.json, checkpoint)")
    s.add_argument("--iterations", type=int, default=None, help="default: the task's paper value")
    s.add_argument("--trajectories", type=int, default=None, help="per iteration (default: paper)")
    s.add_argument("--eval-episodes", type=int, default=25)
    s.add_argument("--demos", default="human", help="human | expert | PATH")
    s.add_argument(
        "--reward",
        default="paper",
        choices=["paper", "v0", "dense"],
        help="paper: H-InDex's; v0: mj_envs v0 dense (DAPG paper); dense: gymnasium-robotics'",
    )
    s.add_argument("--weights", default="official", help="official | random | PATH (encoder weights)")
    s.add_argument("--adapter", default=None, help="BN adapter file, folder or hub id")
    s.add_argument("--momentum", type=float, default=None, help="EMA-BN momentum (default: paper)")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--camera", default=None)
    s.add_argument("--size", type=int, default=256)
    s.add_argument("--quality", default="auto", choices=["auto", "fast", "full"])
    s.add_argument("--device", default=None)
    s.add_argument("--bf16", action="store_true", help="run the encoder in bfloat16")
    s.add_argument("--step-size", type=float, default=0.05)
    s.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.safetensors")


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

    t = sub.add_parser("train", help="BC then DAPG on state or encoder features")
    _add_train_args(t)
    t.set_defaults(func=cmd_train)
    b = sub.add_parser("bc", help="behaviour cloning + evaluation only")
    _add_train_args(b)
    b.set_defaults(func=lambda a: cmd_train(a, bc_only=True))
    e = sub.add_parser("eval", help="evaluate a run's checkpoint (optionally write an mp4)")
    e.add_argument("--ckpt", required=True, help="run folder or checkpoint.safetensors")
    e.add_argument("--episodes", type=int, default=None)
    e.add_argument("--out", default=None)
    e.add_argument("--mp4", default=None, help="write one evaluation rollout as mp4")
    e.set_defaults(func=cmd_eval)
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
