"""``hindex-rl``: tasks, demonstrations, DAPG training and evaluation from the shell.

Every verb's flags are generated from a dataclass (``hindex_repr.cli_app``): ``train`` and
``bc`` take every ``TrainConfig`` field, so each flag reaches the run's ``config.json``; task
choices come from the task registry.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from hindex_repr.cli_app import App, RunFolderArgs, Verb
from hindex_repr.errors import ConfigError
from hindex_repr.io import read_json
from hindex_repr.rundir import BACKGROUNDS, check_writable, eval_file, write_eval

from .bench.runs import SWEEP_FILE
from .bench.sweep import SweepConfig
from .config import TrainConfig, _task_choices, flat_name

TaskName = Annotated[str, tyro.conf.arg(constructor_factory=_task_choices)]


@dataclass
class TasksArgs:
    """The task registry: suite, horizon, cameras, demos and the paper's run settings per task."""

    suite: str | None = None
    """Only this suite's tasks (e.g. adroit)."""
    json: bool = False
    """Print the rows as JSON instead of a table."""


def cmd_tasks(args: TasksArgs) -> int:
    from .tasks import get_task, list_tasks

    rows = [get_task(n).summary() for n in list_tasks(args.suite)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    head = ("task", "suite", "horizon", "cameras", "act", "demos", "traj x iters", "env steps", "EMA m", "success rule")
    table = [
        (
            r["task"],
            r["suite"],
            str(r["horizon"]),
            ",".join(r["cameras"]),
            str(r["act_dim"]),
            f"{r['demos']} ({'/'.join(r['demo_sources'])})",
            f"{r['trajectories']} x {r['iterations']}",
            f"{r['env_steps'] / 1e6:g}M",
            f"{r['ema_momentum']:g}",
            r["success"],
        )
        for r in rows
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *table, strict=True)]
    for line in (head, *table):
        print("  ".join(x.ljust(w) for x, w in zip(line, widths, strict=True)).rstrip())
    return 0


@dataclass
class TrainArgs:
    """BC then DAPG on state or encoder features; OUT becomes a run folder."""

    config: Annotated[TrainConfig, tyro.conf.arg(name="")]
    run: Annotated[RunFolderArgs, tyro.conf.arg(name="")]
    warp_verbose: bool = False
    """Show MuJoCo Warp's banner and its module-load lines (--sim warp); by default only its warnings."""


def _warp_output(verbose: bool) -> None:
    """``--warp-verbose``: Warp's info lines shown, here and in every process this one starts."""
    if verbose:
        from .envs.warp import VERBOSE_ENV

        os.environ[VERBOSE_ENV] = "1"


def _run_train(args: TrainArgs, *, bc_only: bool) -> int:
    import dataclasses

    from .trainer import train

    mode = args.run.mode
    _warp_output(args.warp_verbose)
    cfg = dataclasses.replace(args.config, learner="bc") if bc_only else args.config
    if args.run.dry_run:
        from .trainer import check_execution

        resolved = cfg.resolved()
        check_execution(resolved)  # what a run would refuse, the dry run refuses too
        print(json.dumps(resolved.to_json(), indent=2, sort_keys=True))
        return 0
    if cfg.encoder.weights == "random" and cfg.obs != "state":
        import sys

        print(
            f"{cfg.obs}: RANDOM WEIGHTS (not pretrained): the numbers measure the pipeline, not the representation",
            file=sys.stderr,
        )
    metrics = train(cfg, args.run.out, mode=mode)
    print(f"wrote {metrics} and {args.run.out / 'learning_curve.png'}")
    return 0


def cmd_train(args: TrainArgs) -> int:
    return _run_train(args, bc_only=False)


def cmd_bc(args: TrainArgs) -> int:
    return _run_train(args, bc_only=True)


@dataclass
class EvalArgs:
    """Evaluate a run's policy (mean action, the run's evaluation seeds); optionally an mp4."""

    ckpt: Annotated[Path, tyro.conf.arg(aliases=("--run",))]
    """Run folder (or its checkpoint.safetensors)."""
    episodes: int | None = None
    """Evaluation episodes (default: the run's eval_episodes)."""
    workers: int = 1
    """Parallel environment workers."""
    out: Path | None = None
    """Where to write eval.json (default: RUN/eval/); nothing else in the run folder changes."""
    mp4: Path | None = None
    """Also write one evaluation rollout (every camera side by side) as an mp4 here."""
    backgrounds: int = 0
    """Also evaluate in this many unseen scenes (seeded table and floor textures; the paper's
    visual-generalisation test): a table per scene, eval/backgrounds.json and a PNG of the scenes."""
    strict_sim: bool = False
    """Refuse to evaluate when this machine's simulator or renderer drifted from the reference
    setup (``hindex-rl simcheck``); by default a drifted setup warns with one line."""


def cmd_eval(args: EvalArgs) -> int:
    import numpy as np

    from .evaluate import load_run

    if args.backgrounds < 0:
        raise ConfigError(f"backgrounds={args.backgrounds}: must be >= 0")
    run = load_run(args.ckpt)
    if args.backgrounds:
        return _eval_backgrounds(run, args)
    res = run.evaluate(args.episodes, workers=args.workers, strict_sim=args.strict_sim)
    if res.ema_schedule == "packed":
        streams = run.config.ema.ema_streams
        print(f"note: --workers {args.workers} is more than the release's {streams} EMA-BN streams: consecutive "
              f"episodes of a stream stepped together (schedule 'packed', recorded); --workers {streams} or fewer "
              "times the updates exactly as the release did", file=sys.stderr)  # fmt: skip
    print(
        f"{run.config.task} ({run.config.obs}) iteration {run.iteration}: eval return {res.mean_return:.2f}, "
        f"success {res.success_rate:.2f} over {res.episodes} episodes"
    )
    path = write_eval(
        run.path,
        f"eval_it{run.iteration:04d}_n{res.episodes}.json",
        {
            "iteration": run.iteration,
            "episodes": res.episodes,
            "mean_return": res.mean_return,
            "success_rate": res.success_rate,
            "returns": res.returns,
            "successes": res.successes,
            "simulation": res.simulation,
            **({"ema_schedule": res.ema_schedule} if res.ema_schedule != "none" else {}),
        },
        out=args.out,
    )
    print(f"wrote {path}")
    if args.mp4:
        from .demos import write_mp4

        roll = run.rollout(record=True)
        frames = np.concatenate([roll.frames[k] for k in sorted(roll.frames, key=lambda k: k != "pixels")], axis=2)
        write_mp4(args.mp4, frames)
        print(f"wrote {args.mp4} (return {roll.episode_return:.2f}, success {roll.success})")
    return 0


def _eval_backgrounds(run, args: EvalArgs) -> int:
    import numpy as np

    from .envs import make
    from .plots import contact_sheet

    rows = run.evaluate_backgrounds(args.backgrounds, args.episodes, workers=args.workers)
    print(f"{'scene':<14} {'return':>9} {'success':>8}")
    for r in rows:
        print(f"{r['scene']:<14} {r['mean_return']:>9.2f} {r['success_rate']:>8.2f}")
    out = eval_file(run.path, BACKGROUNDS, args.out).parent
    path = write_eval(run.path, BACKGROUNDS, {"iteration": run.iteration, "scenes": rows}, out=args.out)
    frames = []
    for r in rows:
        env = make(run.task, **(run.config.env_kwargs() | {"background": r["background"]}))
        obs, _ = env.reset(seed=run.config.eval_seeds(1)[0])
        frames.append(obs["pixels"])
        env.close()
    sheet = contact_sheet(
        [np.stack(frames)], out / "backgrounds.png", columns=len(frames), labels=["train, then unseen"]
    )
    print(f"wrote {path} and {sheet}")
    return 0


@dataclass
class DemosRenderArgs:
    """Replay demos and render the task camera(s) into a demo-video dataset (+ a PNG contact sheet)."""

    task: TaskName
    """Task."""
    out: Path
    """Output .npz (a .png contact sheet goes beside it)."""
    source: str = "expert"
    """'human', 'expert' or a demo file path."""
    camera: str | None = None
    """Camera to render (default: the task's first paper camera)."""
    size: int = 256
    """Frame size in pixels."""
    quality: Literal["auto", "fast", "full"] = "auto"
    """'auto' (fast on software GL), 'fast' or 'full'."""
    episodes: int | None = None
    """Only the first N demos."""
    data_dir: Path | None = None
    """Folder holding the demo files (else $HINDEX_DATA_DIR, $HINDEX_HOME/data)."""
    mp4: bool = False
    """Also write one mp4 per episode."""


def cmd_demos_render(args: DemosRenderArgs) -> int:

    from . import demos
    from .plots import contact_sheet

    check_writable(args.out.parent)
    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"episodes={args.episodes}: must be >= 1")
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


@dataclass
class DemosGenerateArgs:
    """Expert-policy rollouts saved as a demo file: those that meet the success rule, or the
    release's DexMV construction (``--construction release``)."""

    task: TaskName
    """Task."""
    out: Path
    """Output .npz demo file."""
    episodes: int = 25
    """Successful episodes to keep."""
    noise: bool = True
    """Add the expert's Gaussian exploration noise (as the paper's video generation did)."""
    seed: int = 123
    """Seeds the first reset and the action noise."""
    keep_failures: bool = False
    """Keep episodes that fail the success rule too."""
    construction: Literal["filtered", "release"] = "filtered"
    """'filtered': noisy rollouts that meet the success rule, the task's horizon long (the paper's
    Adroit demos). 'release': how the H-InDex release built its DexMV demos and training uses them
    (``--demo-construction release``): the first EPISODES noisy rollouts, unfiltered, the task's
    demo length, actions unclipped, in the demo scene, seeded by --seed (a run's seed: train
    with the same seed to get these demos)."""
    scene: str = "demos"
    """DexMV scene the demos are collected in (release construction)."""


def cmd_demos_generate(args: DemosGenerateArgs) -> int:

    from . import demos
    from .demos.experts import release_demos

    if args.episodes < 1:
        raise ConfigError(f"demos generate --episodes {args.episodes}: give the number of episodes to keep, >= 1 "
                          "(e.g. --episodes 25)")  # fmt: skip
    if args.out.is_dir():
        raise ConfigError(f"demos generate --out {args.out} is a folder: name the .npz file to write, e.g. --out "
                          f"{args.out / f'{args.task}_expert_demos.npz'}")  # fmt: skip
    check_writable(args.out.parent)
    if args.construction == "release":
        if not args.noise or args.keep_failures:
            raise ConfigError("--construction release draws noisy rollouts and keeps every one; drop --no-noise and "
                              "--keep-failures")  # fmt: skip
        ds = release_demos(args.task, args.seed, args.episodes, args.scene)
    else:
        ds = demos.generate(args.task, args.episodes, noise=args.noise, seed=args.seed,
                            keep_failures=args.keep_failures)  # fmt: skip
    out = demos.save_demos(ds, args.out)
    print(f"wrote {out}: {len(ds)} episodes kept of {int(ds.extra['attempts'])} attempts"
          + (f" ({args.construction} construction, {len(ds.demos[0])} steps each)" if ds.demos else ""))  # fmt: skip
    return 0 if len(ds) == args.episodes else 1


@dataclass
class AssetsDexMVArgs:
    """Fetch dexmv-sim (pinned commit) and H-InDex's arenas, and migrate them for MuJoCo 4."""

    out: Path | None = None
    """Asset folder to write (default: $HINDEX_HOME/dexmv, where the DexMV tasks look)."""


def cmd_assets_dexmv(args: AssetsDexMVArgs) -> int:
    from .envs.dexmv_fetch import fetch_dexmv_assets

    path = fetch_dexmv_assets(args.out)
    print(f"wrote the DexMV assets to {path} (MANIFEST.json lists the source commits and every edit)")
    return 0


@dataclass
class SweepArgs:
    """Benchmark encoders: encoders x tasks x seeds, each trial a run folder under OUT."""

    config: Annotated[SweepConfig, tyro.conf.arg(name="")]
    out: Path
    """Sweep folder: sweep.json and one run folder per trial ({task}__{encoder}__s{seed})."""
    report: bool = True
    """Write the report (OUT/report/REPORT.md) when the sweep ends."""
    dry_run: bool = False
    """Print the trials the sweep would run (JSON: each resolved config and what will run: weights,
    backend, precision) and, after a short probe of this machine, each trial's estimated wall time,
    peak memory and disk (a table on stderr), then the protocol, its statistic and the protocol
    values your flags replace; nothing is written."""
    warp_verbose: bool = False
    """Show MuJoCo Warp's banner and its module-load lines (--sim warp); by default only its warnings."""
    explicit: Annotated[tuple[str, ...], tyro.conf.Suppress] = ()
    """The flags typed (filled by the command line: ``hindex_repr.cli_app.typed_fields``)."""


TRAIN_PREFIX = "config.train."


def sweep_config(args: SweepArgs) -> SweepConfig:
    """The sweep's config with ``overrides`` = the ``train`` flags the user typed (they win over
    the protocol's values, whatever their value)."""
    import dataclasses

    typed = tuple(sorted(flat_name(f) for f in args.explicit if f.startswith(TRAIN_PREFIX)))
    return dataclasses.replace(args.config, overrides=typed)


def _will_run(cfg: TrainConfig, weights_note: str | None) -> dict[str, str]:
    """What a trial will actually run on this machine: weights, and the encoder's backend and
    precision as they resolve here (``auto`` resolved), not as requested."""
    if cfg.obs == "state":
        return {"weights": "none (privileged state)"}

    from hindex_repr.backends import resolve_backend
    from hindex_repr.hardware import check_device, resolve_precision

    device = check_device(cfg.execution.device)
    backend, why = resolve_backend(cfg.encoder.encoder_backend, device)  # type: ignore[arg-type]
    precision = resolve_precision("bf16" if cfg.encoder.bf16 else cfg.encoder.precision, device)
    weights = "RANDOM WEIGHTS" if cfg.encoder.weights == "random" else cfg.encoder.weights
    if weights_note:
        weights += f" ({weights_note})"
    return {"weights": weights, "device": device, "backend": f"{backend} ({why})", "precision": precision}


def cmd_sweep(args: SweepArgs) -> int:
    import logging

    from .bench import enumerate_trials, run_sweep
    from .bench.sweep import plan_weights
    from .protocols import STATISTICS, get_protocol

    config = sweep_config(args)
    _warp_output(args.warp_verbose)
    if args.dry_run:
        tasks, encoders, _ = config.grid()
        weights = plan_weights(config, tasks, encoders)
        asked = dict.fromkeys(weights.skipped, config.train.encoder.weights)
        trials = enumerate_trials(config, weights.weights | asked)
        estimates = {}
        if config.estimate:
            from .bench.estimate import estimate_trials, format_table
            from .bench.sweep import budget_refusals

            runnable = [t for t in trials if t.encoder not in weights.skipped]
            estimates = estimate_trials(runnable, out=args.out, parallel=config.parallel,
                                        in_process=config.backend == "local" and config.parallel == 1)  # fmt: skip
            print("\n".join(format_table(runnable, estimates, config.parallel)), file=sys.stderr)
            refuse, warn = budget_refusals(estimates, args.out, config.parallel, config.force)
            for line in [*(f"warning: {w}" for w in warn), *(f"error: {r}; a sweep would refuse it" for r in refuse)]:
                print(line, file=sys.stderr)
        protocol = get_protocol(config.protocol)
        print(f"protocol {protocol.name}: {protocol.summary}", file=sys.stderr)
        print(f"statistic: {protocol.statistic} ({STATISTICS[protocol.statistic]})", file=sys.stderr)
        for line in [config.replaced_line(), *weights.lines()]:
            if line:
                print(line, file=sys.stderr)
        plan = [
            {
                "name": t.name,
                "protocol": protocol.name,
                "statistic": protocol.statistic,
                "runs": {"skipped": weights.skipped[t.encoder]}
                if t.encoder in weights.skipped
                else _will_run(t.config, "official weights unavailable" if t.encoder in weights.missing else None),
                "config": t.config.resolved().to_json(),
            }
            | ({"estimate": estimates[t.name].to_json()} if t.name in estimates else {})
            for t in trials
        ]
        print(json.dumps(plan, indent=2))
        return 2 if estimates and refuse else 0
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s", datefmt="%H:%M:%S"))
    logger = logging.getLogger("hindex_rl")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    sweep = run_sweep(config, args.out)
    doc = json.loads(sweep.read_text())
    status = [t["status"] for t in doc["trials"].values()]
    print(f"wrote {sweep}: {status.count('done')} of {len(status)} trials done", end="")
    print(f"; skipped {', '.join(doc['skipped_encoders'])}" if doc["skipped_encoders"] else "")
    for enc, why in doc["skipped_encoders"].items():
        print(f"  skipped {enc}: {why}")
    for name, t in doc["trials"].items():
        if t["status"] != "done":
            print(f"  {t['status']} {name}: {t.get('error', '')}")
    if args.report and "done" in status:
        print(f"wrote {_report(args.out, None)}")
    return 0 if status.count("done") == len(status) else 1


def _report(sweep: Path, out: Path | None, margin: float = 10.0) -> Path:
    """Build the report and print every run folder it left out (and why) on the console."""
    from .bench import build_report

    notes: list[str] = []
    path = build_report(sweep, out, notes_out=notes, margin=margin)
    for n in notes:
        print(f"  {n}")
    return path


@dataclass
class ReportArgs:
    """Figures, success table and aggregate statistics of a sweep, from its run folders alone."""

    sweep: tyro.conf.Positional[Path]
    """Sweep folder (or any folder of RL run folders)."""
    out: Path | None = None
    """Where to write the report (default: SWEEP/report)."""
    margin: float = 10.0
    """Equivalence margin in success points of the comparison with the published numbers (as
    ``hindex-rl verify --margin``)."""


def cmd_report(args: ReportArgs) -> int:
    print(f"wrote {_report(args.sweep, args.out, args.margin)}")
    return 0


@dataclass
class VerifyArgs:
    """Hold a sweep's numbers against the published ones: an equivalence test per cell and per
    encoder, with the verdict reproduced / not reproduced / inconclusive (underpowered)."""

    sweep: tyro.conf.Positional[Path]
    """Sweep folder."""
    against: Literal["hindex-paper", "cortexbench", "rrl-logs"] | None = None
    """Reference set (default: the one published under the sweep's protocol)."""
    margin: float = 10.0
    """Equivalence margin in success points: a cell is reproduced when the 90% CI of (measured -
    published) lies inside +- this."""


def simulators_line(runs: list) -> str:
    """Which simulators a sweep's runs ran on (``verify`` names them: the published numbers were all
    made on MuJoCo C, so a ``--sim warp`` run is compared only as the protocol's departure it is)."""
    from collections import Counter

    from .bench.report import sim_label

    counts = Counter(sim_label(r.simulation) for r in runs)
    text = ", ".join(f"{sim} ({n} runs)" for sim, n in sorted(counts.items()))
    mixed = "; the sweep mixes simulators: see the report's Simulation table" if len(counts) > 1 else ""
    return f"simulator: {text}{mixed}"


def cmd_verify(args: VerifyArgs) -> int:
    """Exit 1 when any cell or encoder is ``not reproduced``, 0 otherwise (reproduced or inconclusive),
    2 on bad input."""

    from .bench.references import REFERENCE_SETS, against_published
    from .bench.report import check_cells, collect_runs

    sweep_file = args.sweep / SWEEP_FILE
    if not sweep_file.is_file():
        raise ConfigError(f"{args.sweep} has no sweep.json; give a folder written by `hindex-rl sweep`")
    doc = read_json(sweep_file, what="sweep file")
    runs, notes = collect_runs(args.sweep, set(doc.get("trials", {})))
    for n in notes:
        print(f"  {n}")
    if not runs:
        raise ConfigError(f"{args.sweep} holds no finished trials to compare; run the sweep first")
    check_cells(runs)
    protocol = doc.get("protocol")
    if args.against and REFERENCE_SETS[args.against].protocol != protocol:
        want = REFERENCE_SETS[args.against].protocol
        raise ConfigError(
            f"{args.against} was published under protocol {want!r}, this sweep ran {protocol!r}: different "
            f"protocols are never compared; run `hindex-rl sweep --protocol {want} ...`"
        )
    cmp = against_published(runs, protocol, args.against, margin=args.margin)
    if not cmp.rows and cmp.left_out:
        name, why = next(iter(sorted(cmp.left_out.items())))
        raise ConfigError(
            f"nothing to compare: none of the {len(cmp.left_out)} runs with a published cell is the record "
            f"of protocol {protocol!r} (e.g. {name}: {why}); run the protocol's own settings, without flags that "
            "change them"
        )
    if not cmp.rows:
        known = ", ".join(f"{n} ({rs.protocol})" for n, rs in REFERENCE_SETS.items())
        raise ConfigError(
            f"nothing to compare: no published cell matches this sweep's protocol {protocol!r} and its "
            f"tasks/encoders; references: {known}"
        )
    for line in cmp.headline():
        print(line)
    print(simulators_line(runs))
    print("\n".join(cmp.table()))
    for line in cmp.legend() + cmp.context:
        print(f"  {line}")
    counts = {v: sum(r["verdict"] == v for r in cmp.rows) for v in dict.fromkeys(r["verdict"] for r in cmp.rows)}
    print(f"{cmp.reference} (margin ±{args.margin:g} points): " + ", ".join(f"{n} {v}" for v, n in counts.items()))
    return cmp.exit_code


@dataclass
class SimcheckArgs:
    """Check this machine's simulator and renderer against the library's reference setup: the
    simulation fingerprint every run records in config.json (``hindex_rl.simcheck``)."""

    task: TaskName = "door"
    """Task whose reference episode is replayed (and whose cameras render)."""
    pixels: bool = True
    """Also compare the first frame of each camera with the shipped reference image."""
    quality: Literal["auto", "fast", "full"] = "auto"
    """Render quality to check ('auto': what a run here would use)."""
    scene: str | None = None
    """DexMV scene (rl or demos; default the RL scene)."""
    record: Path | None = None
    """Write this machine's reference for the task into this folder instead of checking (maintainers:
    the shipped references live in src/hindex_rl/data/sim-reference)."""
    protocol: str | None = None
    """Check (or --record) the cameras this protocol of record renders for the task (cortexbench's pen:
    vil_camera; rrl's relocate: bottom, cam2, cam3); default: the task's cameras to check, and the
    task's and every protocol's cameras to record."""
    cameras: tuple[str, ...] = ()
    """Cameras to check or record, by name (overrides --protocol)."""


def cmd_simcheck(args: SimcheckArgs) -> int:
    """Exit 0 when every check is identical or close to the reference, 1 when one drifted or could
    not run (no reference for it: ``unchecked``)."""
    from . import simcheck
    from .tasks import get_task

    spec = get_task(args.task)
    if args.scene is not None:
        spec.scene_kwargs(args.scene)  # an unknown scene: one line, not ignored
    cams = tuple(args.cameras) or (simcheck.protocol_cameras(spec, args.protocol) if args.protocol else ())
    if args.record is not None:
        for path in simcheck.record(spec, args.record, scene=args.scene, cameras=cams or None):
            print(f"wrote {path}")
        return 0
    kwargs = {"quality": args.quality, **(spec.scene_kwargs(args.scene) if args.scene else {}),
              **({"cameras": cams} if cams else {})}  # fmt: skip
    fp = simcheck.fingerprint(spec, kwargs, pixels=args.pixels)
    print(simcheck.describe(fp))
    rep = fp["replay"]
    print(f"  replay: {rep['verdict']}" + (f" (max |diff| {rep['max_abs_diff']:.3g} over {rep['steps']} steps)"
                                          if "max_abs_diff" in rep else f" ({rep.get('hint', '')})"))  # fmt: skip
    for cam, r in (fp.get("render") or {}).items():
        if isinstance(r, dict) and "mean_abs_diff" in r:
            diff = f"mean |diff| {r['mean_abs_diff']:.3f}/255, max {r['max_abs_diff']}"
            print(f"  {cam} ({fp['quality']}): {r['verdict']} ({diff})")
        elif isinstance(r, dict):
            print(f"  {cam}: {r['verdict']}" + (f" ({r['hint']})" if r.get("hint") else ""))
    print(f"  setup id {fp['setup']} (a sweep table mixing setup ids is flagged)")
    return 1 if fp["verdict"] in ("drifted", "unchecked") else 0


APP = App(
    "hindex-rl",
    "Dexterous-hand tasks from pixels, demonstrations, and DAPG on any hindex_repr encoder.",
    [
        Verb("tasks", TasksArgs, cmd_tasks, "list the registered tasks and their paper settings"),
        Verb("train", TrainArgs, cmd_train, "BC then DAPG on state or encoder features"),
        Verb("bc", TrainArgs, cmd_bc, "behaviour cloning + evaluation only"),
        Verb("eval", EvalArgs, cmd_eval, "evaluate a run's policy (optionally write an mp4)"),
        Verb("sweep", SweepArgs, cmd_sweep, "benchmark encoders x tasks x seeds (local pool or Ray)"),
        Verb("report", ReportArgs, cmd_report, "figures, success table and IQM of a sweep's run folders"),
        Verb("verify", VerifyArgs, cmd_verify, "does a sweep reproduce the published numbers? (equivalence test)"),
        Verb("demos render", DemosRenderArgs, cmd_demos_render, "replay demos and render them to a video dataset"),
        Verb("demos generate", DemosGenerateArgs, cmd_demos_generate,
             "expert rollouts as a demo file (success-filtered, or the release construction)"),
        Verb("assets dexmv", AssetsDexMVArgs, cmd_assets_dexmv, "fetch and migrate the DexMV assets (dexmv-sim)"),
        Verb("simcheck", SimcheckArgs, cmd_simcheck, "is this simulator and renderer the reference one? (drift check)"),
    ],
)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hindex-rl`` command."""
    return APP.main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
