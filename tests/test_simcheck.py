"""Sweeps that account for themselves: the simulation fingerprint, software GL detected by what it
is, the cost estimate, and progress inside trials."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hindex_repr.errors import SimulationDriftError
from hindex_rl import simcheck
from hindex_rl.cli import main
from hindex_rl.config import TrainConfig
from hindex_rl.progress import PhaseLog

# --- software GL --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("renderer", "software", "quality"),
    [
        ("llvmpipe (LLVM 15.0.6, 256 bits)", True, "fast"),
        ("softpipe", True, "fast"),
        ("Google SwiftShader", True, "fast"),
        ("NVIDIA H100 80GB HBM3/PCIe/SSE2", False, "full"),
        (None, False, "full"),
    ],
)
def test_auto_quality_reads_the_gl_renderer_not_the_backend_name(monkeypatch, renderer, software, quality) -> None:
    from hindex_rl.envs import gl
    from hindex_rl.envs.render import resolve_quality

    monkeypatch.setattr(gl, "backend_in_use", lambda: "egl")
    monkeypatch.setattr(gl, "renderer_string", lambda: renderer)
    assert gl.is_software_gl() is software
    assert resolve_quality("auto") == quality
    assert gl.gl_record() == {"backend": "egl", "renderer": renderer, "software": software}
    monkeypatch.setattr(gl, "backend_in_use", lambda: "osmesa")  # OSMesa is software whatever it says
    assert gl.is_software_gl() and resolve_quality("auto") == "fast"


@pytest.mark.skipif(ctypes.util.find_library("EGL") is None, reason="no libEGL on this machine")
def test_a_real_egl_context_names_its_renderer_and_auto_follows_it(shared_data) -> None:
    """In a fresh process with MUJOCO_GL=egl: the renderer string comes from the context, auto
    quality follows it, and a frame renders (Mesa's EGL on a CPU machine: llvmpipe, fast)."""
    code = textwrap.dedent("""
        import json
        from hindex_rl.envs import gl, make
        from hindex_rl.envs.render import resolve_quality
        name = gl.renderer_string()
        if name is None:
            print(json.dumps({"context": False}))
        else:
            env = make("door", "pixels", width=32, height=32)
            obs, _ = env.reset(seed=0)
            print(json.dumps({"context": True, "renderer": name, "software": gl.is_software_gl(),
                              "quality": env.render_config.quality, "recorded": env.render_config.gl_renderer,
                              "auto": resolve_quality("auto"), "mean": float(obs["pixels"].mean())}))
            env.close()
    """)
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    if not got["context"]:
        pytest.skip("libEGL is installed but makes no context here (no EGL device)")
    software = any(s in got["renderer"].lower() for s in ("llvmpipe", "softpipe", "swrast"))
    assert got["software"] is software and got["recorded"] == got["renderer"]
    assert got["quality"] == got["auto"] == ("fast" if software else "full")
    assert got["mean"] > 0  # a frame, not a blank buffer


# --- the simulation fingerprint -----------------------------------------------------------------


def _patched(patch):
    """An env factory that edits each built env's model (a changed simulator)."""
    from hindex_rl.envs import make

    def build(obs, **kw):
        env = make("door", obs, **kw)
        patch(env.model)
        return env

    return build


def test_the_fingerprint_catches_a_patched_model_and_a_moved_light(shared_data, rendering, tmp_path, caplog) -> None:
    ref = tmp_path / "ref"
    simcheck.record("door", ref, qualities=("fast",))
    same = simcheck.fingerprint("door", {"quality": "fast"}, pixels=True, references=ref)
    assert same["verdict"] == "identical" and same["replay"]["max_abs_diff"] == 0.0
    assert same["render"]["top"]["verdict"] == "identical"
    assert same["versions"]["mujoco"] and same["gl"]["backend"] and same["quality"] == "fast"

    def stronger(model):
        model.actuator_gainprm[:, 0] *= 1.05  # 5 % stronger actuators

    moved = simcheck.fingerprint("door", {"quality": "fast"}, references=ref, env_factory=_patched(stronger))
    assert moved["verdict"] == "drifted" and moved["replay"]["max_abs_diff"] > simcheck.REPLAY_CLOSE
    assert moved["setup"] != same["setup"]

    def light(model):
        model.light_pos[:] += np.array([0.6, -0.4, 0.0])  # every light moved sideways

    lit = simcheck.fingerprint("door", {"quality": "fast"}, pixels=True, references=ref, env_factory=_patched(light))
    assert lit["replay"]["verdict"] == "identical"  # the physics did not change...
    assert lit["render"]["top"]["verdict"] == "drifted" and lit["verdict"] == "drifted"  # ...the pixels did
    assert "top frame drifted" in simcheck.describe(lit)

    with pytest.raises(SimulationDriftError, match=r"top frame drifted.*--strict-sim"):
        simcheck.enforce(lit, strict=True)
    with caplog.at_level("WARNING", logger="hindex_rl.simcheck"):
        simcheck.enforce(lit, strict=False)
    (warning,) = [r.getMessage() for r in caplog.records]
    assert "simulation drifted" in warning and "\n" not in warning  # one line


def test_the_shipped_reference_matches_this_machine(shared_data, rendering) -> None:
    """The references under hindex_rl/data/sim-reference were recorded on one named setup; on
    this one the door replay and frame are identical or within the documented tolerances."""
    from importlib import metadata

    from hindex_repr.hardware import machine_line

    fp = simcheck.fingerprint("door", {"quality": "fast"}, pixels=True)
    recorded = fp["reference"]["recorded_on"]
    assert recorded["mujoco"] and recorded["machine"]
    if fp["verdict"] == "drifted" and (recorded["machine"], recorded["mujoco"]) != (
        machine_line(),
        metadata.version("mujoco"),
    ):  # another CPU or mujoco may legitimately drift: that is what the guard is for
        pytest.skip(f"references recorded on {recorded['machine']}, mujoco {recorded['mujoco']}: "
                    f"{simcheck.describe(fp)}")  # fmt: skip
    assert fp["verdict"] in ("identical", "close"), simcheck.describe(fp)


def test_strict_sim_refuses_a_drifted_run_in_one_line(shared_data, monkeypatch, tmp_path, capsys) -> None:
    drifted = {"verdict": "drifted", "versions": {"mujoco": "9.9"}, "gl": {"renderer": "x"}, "setup": "s",
               "replay": {"verdict": "drifted", "max_abs_diff": 0.5, "steps": 50}, "reference": None}  # fmt: skip
    monkeypatch.setattr(simcheck, "fingerprint", lambda *a, **k: drifted)
    argv = ["train", "--task", "door", "--obs", "state", "--out", str(tmp_path / "r"), "--strict-sim"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "replay drifted" in err[0] and "--strict-sim" in err[0]
    assert not (tmp_path / "r" / "metrics.csv").exists()


def test_a_run_records_its_fingerprint_and_the_report_flags_mixed_setups(shared_data, tmp_path) -> None:
    from hindex_rl.bench import SweepConfig, build_report, run_sweep

    train = TrainConfig.from_flat(demos="expert", num_demos=2, horizon=8, eval_episodes=1, bc_epochs=1)
    cfg = SweepConfig(encoders=("state",), tasks=("door",), seeds=("0", "1"), protocol="bc", train=train)
    out = tmp_path / "s"
    doc = json.loads(run_sweep(cfg, out, progress=False).read_text())
    sim = json.loads((out / "door__state__s0" / "config.json").read_text())["simulation"]
    assert sim["replay"]["verdict"] in ("identical", "close") and sim["setup"]
    md = build_report(out).read_text()
    assert "## Simulation" in md and "mixes" not in md
    # predicted (the probe) beside actual
    est = doc["trials"]["door__state__s0"]["estimate"]
    assert est["wall_s"] > 0 and set(est["phases"]) == {"start", "demos", "bc", "eval", "rl", "finish"}
    assert "## Cost: predicted before launch vs actual" in md
    # another machine's run of the same cell: a different setup, flagged
    path = out / "door__state__s1" / "config.json"
    other = json.loads(path.read_text())
    other["simulation"] = {**other["simulation"], "setup": "0123456789ab", "versions": {"mujoco": "4.0.1"}}
    path.write_text(json.dumps(other))
    md = build_report(out).read_text()
    assert "this table mixes 2 simulation setups" in md and "mujoco 4.0.1" in md


# --- the cost estimate --------------------------------------------------------------------------


def test_sweep_dry_run_prints_an_estimate_per_trial_and_in_total(shared_data, capsys) -> None:
    argv = ["sweep", "--dry-run", "--encoders", "state", "--tasks", "door", "--seeds", "0,1", "--protocol", "dapg",
            "--iterations", "3", "--trajectories", "4", "--workers", "1", "--out", "unused"]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    plan = json.loads(captured.out)
    walls = [t["estimate"]["wall_s"] for t in plan]
    assert len(walls) == 2 and all(w > 0 for w in walls) and walls[0] == walls[1]  # one layout, one probe
    rl = plan[0]["estimate"]["phases"]["rl"]
    assert rl > 0 and plan[0]["estimate"]["disk_mb"] > 0 and plan[0]["estimate"]["peak_mem_mb"] > 0
    lines = captured.err.strip().splitlines()
    assert lines[0].split() == ["trial", "wall", "peak", "mem", "disk"]
    firsts = [ln.split()[0] for ln in lines]
    assert firsts[1 : firsts.index("total") + 1] == ["door__state__s0", "door__state__s1", "total"]
    assert "statistic: last3" in captured.err  # then the protocol, its statistic (and any replaced values)


# --- progress inside trials ---------------------------------------------------------------------


def test_phase_lines_are_throttled_but_never_silent_for_long(monkeypatch) -> None:
    import hindex_rl.progress as progress

    now = [0.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: now[0])
    lines: list[str] = []
    log = PhaseLog("door__rrl__s0", every=20.0, emit=lines.append, heartbeat=False)
    log.start("rendering demos", 25, "demos")
    for k in range(1, 26):  # a demo every 4 s: a line every 20 s, not 25 lines
        now[0] += 4.0
        log.update(k)
    log.end()
    assert lines[0] == "door__rrl__s0: rendering demos: 0/25 demos"
    assert len(lines) == 1 + 5 + 1
    assert ("ETA" in lines[1] and "20/25" in lines[-2]) or "25/25" in lines[-2]
    assert lines[-1].startswith("door__rrl__s0: rendering demos: 25/25 demos in")


def test_a_step_without_news_still_gets_a_line() -> None:
    """The heartbeat repeats the status when a phase gives no news (an encoder compiling)."""
    import time

    lines: list[str] = []
    with PhaseLog("t", every=0.3, emit=lines.append) as log:
        log.start("loading the encoder and starting env workers", 2, "workers")
        time.sleep(1.2)
    assert len(lines) >= 3 and "no news for" in lines[-1] and "loading the encoder" in lines[-1]


@pytest.mark.integration
def test_a_pixel_trial_reports_every_phase(shared_data, rendering, tmp_path) -> None:
    from hindex_rl.trainer import train

    lines: list[str] = []
    cfg = TrainConfig.from_flat(task="door", obs="encoder:rrl", weights="random", demos="expert", num_demos=2,
                                horizon=6, demo_steps=6, eval_episodes=2, bc_epochs=2, iterations=1, trajectories=2,
                                size=48, workers=1)  # fmt: skip
    with PhaseLog("t", every=0.0, emit=lines.append) as log:
        train(cfg, tmp_path / "r", progress=log)
    text = "\n".join(lines)
    for phase in ("rendering demos", "encoding demo frames", "behaviour cloning", "evaluating", "DAPG: 1/1"):
        assert phase in text, text
    assert "iteration 1: sampled 2/2 episodes" in text


# --- references per mujoco version, and checks that could not run -------------------------------


@pytest.mark.parametrize("task", ["door", "hammer", "pen", "relocate"])
def test_the_installed_mujoco_replays_its_own_shipped_reference(shared_data, task) -> None:
    """Every mujoco the package admits has recorded states for every task (pen moved 5.0e-05 from
    4.1.0 to 4.2.0, door 1.13 from 4.0.1 to 4.1.0): on the installed one the replay is identical."""
    from importlib import metadata

    installed = metadata.version("mujoco")
    shipped = simcheck.Reference.versions(task)
    assert installed in shipped, (
        f"no {task} reference recorded with mujoco {installed} (shipped: {shipped}); record it with "
        f"`hindex-rl simcheck --task {task} --record src/hindex_rl/data/sim-reference`, or pin a shipped mujoco"
    )
    fp = simcheck.fingerprint(task)
    assert fp["reference"]["own_version"] and fp["reference"]["recorded_on"]["mujoco"] == installed
    assert fp["replay"]["verdict"] == "identical", simcheck.describe(fp)


def test_every_reference_has_the_same_mujoco_versions() -> None:
    keys = sorted(p.name.removesuffix(".safetensors") for p in simcheck.reference_dir().glob("*.safetensors")
                  if "@" not in p.name)  # fmt: skip
    versions = {k: sorted(simcheck.Reference.versions(k)) for k in keys}
    assert len(keys) >= 13 and len({tuple(v) for v in versions.values()}) == 1, versions
    scene = simcheck.Reference.load("pour__demos")
    assert scene is not None and scene.meta["scene"] == "demos"  # a plain-string scene name reads back


def test_a_mujoco_without_its_own_reference_says_which_one_it_was_checked_against(
    shared_data, tmp_path, monkeypatch
) -> None:
    import shutil

    import torch

    from hindex_repr.tensors import read_safetensors, save_safetensors_atomic

    ref = tmp_path / "ref"
    simcheck.record("door", ref, qualities=())
    real = simcheck.simulation_versions
    monkeypatch.setattr(simcheck, "simulation_versions", lambda *a: {**real(*a), "mujoco": "9.9.9"})
    fp = simcheck.fingerprint("door", references=ref)
    assert fp["verdict"] == "identical" and fp["reference"]["own_version"] is False
    assert "none shipped for mujoco 9.9.9" in simcheck.describe(fp)
    # 9.9.9's own states (here: moved), beside the primary: that version is checked against them
    tensors, meta = read_safetensors(ref / "door.safetensors")
    meta["recorded_on"] = json.dumps({**json.loads(meta["recorded_on"]), "mujoco": "9.9.9"})
    save_safetensors_atomic(ref / "door@mujoco-9.9.9.safetensors",
                            {**tensors, "states": tensors["states"] + 1e-3}, meta)  # fmt: skip
    fp = simcheck.fingerprint("door", references=ref)
    assert fp["reference"]["own_version"] and fp["reference"]["primary"]["max_abs_diff"] == pytest.approx(1e-3)
    assert fp["verdict"] == "drifted" and fp["replay"]["max_abs_diff"] == pytest.approx(1e-3)
    # recording on another mujoco adds that version's states and never replaces the primary
    shutil.copy(ref / "door.safetensors", tmp_path / "primary.safetensors")
    monkeypatch.setattr(simcheck, "simulation_versions", lambda *a: {**real(*a), "mujoco": "9.9.8"})
    (written,) = simcheck.record("door", ref, qualities=())
    assert written.name == "door@mujoco-9.9.8.safetensors"
    assert (ref / "door.safetensors").read_bytes() == (tmp_path / "primary.safetensors").read_bytes()
    assert torch.equal(read_safetensors(written)[0]["actions"], tensors["actions"])
    assert simcheck.Reference.versions("door", ref)[1:] == ["9.9.8", "9.9.9"]


def test_a_camera_without_a_reference_image_is_unchecked_and_strict_sim_names_it(
    shared_data, rendering, tmp_path, caplog
) -> None:
    ref = tmp_path / "ref"
    simcheck.record("door", ref, qualities=("fast",))  # no full-quality image
    fp = simcheck.fingerprint("door", {"quality": "full"}, pixels=True, references=ref)
    assert fp["replay"]["verdict"] == "identical"
    assert fp["render"]["top"]["verdict"] == "unchecked" and fp["verdict"] == "unchecked"
    assert "top frame (no reference image door__top__full.png) unchecked" in simcheck.describe(fp)
    with pytest.raises(SimulationDriftError, match=r"top frame .*unchecked.*Refusing to start \(--strict-sim\)"):
        simcheck.enforce(fp, strict=True)
    with caplog.at_level("INFO", logger="hindex_rl.simcheck"):
        simcheck.enforce(fp, strict=False)  # runs, and says what went unchecked
    assert any("unchecked" in r.getMessage() for r in caplog.records)
    # a task without any reference: unchecked too, never identical
    empty = simcheck.fingerprint("door", references=tmp_path / "none")
    assert empty["verdict"] == "unchecked" and simcheck.unchecked(empty)


def test_simcheck_exits_1_on_an_unchecked_camera(shared_data, rendering, tmp_path, monkeypatch, capsys) -> None:
    ref = tmp_path / "ref"
    simcheck.record("door", ref, qualities=("fast",))
    monkeypatch.setattr(simcheck, "reference_dir", lambda: ref)
    assert main(["simcheck", "--task", "door", "--quality", "full"]) == 1
    out = capsys.readouterr().out
    assert "top: unchecked (no reference image door__top__full.png)" in out
    assert main(["simcheck", "--task", "door", "--quality", "fast"]) == 0


SUPPORTED_MUJOCO = ("4.0.1", "4.1.0", "4.2.0")
"""pyproject's mujoco>=4.0.1,<4.3: the versions the references must cover."""


def _protocol_task_cameras() -> list[tuple[str, str, str]]:
    """(protocol, task, camera) for every camera each published protocol renders on each of its
    tasks, read from the protocol records (not from simcheck)."""
    from hindex_rl.protocols import get_protocol, list_protocols
    from hindex_rl.tasks import get_task

    out = []
    for name in list_protocols():
        p = get_protocol(name)
        for task in p.tasks:
            for cam in p.values(task).get("cameras") or get_task(task).cameras:
                out.append((name, task, cam))
    assert ("cortexbench", "pen", "vil_camera") in out and ("rrl", "relocate", "bottom") in out
    return out


@pytest.mark.parametrize("mujoco", SUPPORTED_MUJOCO)
def test_every_camera_of_every_protocol_of_record_has_a_reference_on_every_mujoco(mujoco) -> None:
    # issue 43: every CortexBench pen run (vil_camera) and every rrl relocate run (bottom) was unchecked
    from hindex_rl.tasks import get_task

    missing = []
    for protocol, task, cam in _protocol_task_cameras():
        key = simcheck.reference_key(get_task(task), {})
        ref = simcheck.Reference.load(key, mujoco=mujoco)
        assert ref is not None and mujoco in simcheck.Reference.versions(key)
        missing += [f"{protocol}/{task}/{cam}/{q}" for q in ("fast", "full") if ref.frame(cam, q) is None]
    assert missing == []


def test_simcheck_record_takes_the_protocols_cameras(shared_data, rendering, tmp_path, capsys) -> None:
    # issue 43: --record wrote only the task's default camera
    ref = tmp_path / "ref"
    assert main(["simcheck", "--task", "pen", "--protocol", "cortexbench", "--record", str(ref)]) == 0
    assert sorted(p.name for p in ref.glob("*.png")) == ["pen__vil_camera__fast.png", "pen__vil_camera__full.png"]
    assert main(["simcheck", "--task", "relocate", "--cameras", "bottom", "--record", str(ref / "r")]) == 0
    assert sorted(p.name for p in (ref / "r").glob("*.png")) == ["relocate__bottom__fast.png",
                                                                 "relocate__bottom__full.png"]  # fmt: skip
    # by default: the task's cameras and every protocol of record's
    simcheck.record("pen", ref / "all", qualities=("fast",))
    assert sorted(p.name for p in (ref / "all").glob("*.png")) == ["pen__vil_camera__fast.png",
                                                                   "pen__vil_camera_near__fast.png"]  # fmt: skip
    # a camera added to a folder holding the states leaves them untouched
    before = (ref / "pen.safetensors").read_bytes()
    simcheck.record("pen", ref, qualities=("fast",), cameras=("vil_camera_near",))
    assert (ref / "pen.safetensors").read_bytes() == before and (ref / "pen__vil_camera_near__fast.png").is_file()
    capsys.readouterr()


# --- estimates that hold --------------------------------------------------------------------------


def _probe(**kw):
    from hindex_rl.bench.estimate import Probe

    base = {"start_s": 1.0, "step_s": 0.001, "demo_frame_s": 1.0, "update_s_per_sample": 0.0,
            "bc_s_per_sample": 0.0, "rss_mb": 100.0, "feature_dim": 2048, "frame_bytes": 3 * 64 * 64,
            "probe_s": 1.0}  # fmt: skip
    return Probe(**{**base, **kw})


def test_an_adroit_demo_is_costed_at_its_own_length_not_the_horizon(tmp_path, monkeypatch) -> None:
    from hindex_rl.bench.estimate import demo_length, estimate
    from hindex_rl.demos import save_demos
    from hindex_rl.demos.sets import Demo, DemoSet

    monkeypatch.setenv("HINDEX_DATA_DIR", str(tmp_path / "nothing-here"))
    smoke = TrainConfig.from_flat(
        task="door", obs="encoder:rrl", demos="expert", num_demos=5, horizon=100, learner="bc"
    )
    assert demo_length(smoke) == 200  # the expert's rollouts are 200 steps whatever --horizon says
    assert estimate(smoke.resolved(), _probe()).phases["demos"] == pytest.approx(5 * 200 * 1.0)
    assert demo_length(smoke.replace(demo_steps=30)) == 30
    pour = TrainConfig.from_flat(task="pour", obs="encoder:rrl", demos="expert", demo_construction="release", horizon=7)
    assert demo_length(pour) == 100  # DexMV's release demos: the task's demo_length
    # a demo file on disk: its own lengths
    demo = [Demo(init_state={}, observations=np.zeros((n, 39)), actions=np.zeros((n, 28)), rewards=np.zeros(n))
            for n in (30, 50)]  # fmt: skip
    path = save_demos(DemoSet(task="door", source="file", demos=demo, path=None, sha256="", extra={}),
                      tmp_path / "mine.npz")  # fmt: skip
    assert demo_length(smoke.replace(demos=str(path), num_demos=2)) == 40


def test_state_demos_are_replayed_by_every_trial_and_the_learning_curve_is_priced(monkeypatch) -> None:
    from hindex_rl.bench import estimate as est

    monkeypatch.setenv("HINDEX_DATA_DIR", "/nonexistent")
    state = TrainConfig.from_flat(task="door", obs="state", demos="expert", num_demos=5, learner="bc", bc_epochs=3)
    p = _probe(demo_frame_s=0.01, bc_s_per_sample=0.001, finish_s=0.7)
    first, later = est.estimate(state.resolved(), p), est.estimate(state.resolved(), p, demos_cached=True)
    # 5 expert demos of 200 steps, each replayed at 10 ms per step, by the first trial and by every later one
    assert first.phases["demos"] == later.phases["demos"] == pytest.approx(5 * 200 * 0.01)
    assert first.phases["bc"] == pytest.approx(3 * 1000 * 0.001) and first.phases["finish"] == 0.7
    assert first.wall_s == pytest.approx(sum(first.phases.values()))
    pixels = state.replace(obs="encoder:rrl")
    assert est.estimate(pixels.resolved(), p, demos_cached=True).phases["demos"] == 0.0  # the feature cache


def test_a_dapg_iterations_evaluation_costs_only_what_outlasts_the_value_fit() -> None:
    from hindex_rl.bench import estimate as est

    dapg = TrainConfig.from_flat(task="door", obs="state", learner="dapg", iterations=3, trajectories=4, horizon=10,
                                 eval_episodes=2).resolved()  # fmt: skip
    # one evaluation: 2 episodes x 10 steps x 10 ms = 0.2 s; an iteration's value fit: 40 samples x 1 ms = 0.04 s
    serial = est.estimate(dapg, _probe(step_s=0.01, vf_s_per_sample=0.001)).phases["eval"]
    beside = est.estimate(dapg, _probe(step_s=0.01, vf_s_per_sample=0.001, eval_overlaps=True)).phases["eval"]
    hidden = est.estimate(dapg, _probe(step_s=0.01, vf_s_per_sample=0.1, eval_overlaps=True)).phases["eval"]
    assert serial == pytest.approx(4 * 0.2)  # after BC and after each of the 3 iterations
    assert beside == pytest.approx(4 * 0.2 - 3 * 0.04)
    assert hidden == pytest.approx(0.2)  # a fit longer than the evaluation hides it: only the one after BC


def test_a_bc_trials_probe_times_no_dapg_update(shared_data, monkeypatch) -> None:
    from hindex_rl import algos
    from hindex_rl.bench import estimate as est

    def no_update(*a, **k):
        raise AssertionError("a BC trial's probe ran a DAPG update")

    monkeypatch.setattr(algos, "dapg_update", no_update)
    bc = TrainConfig.from_flat(task="door", obs="state", demos="expert", num_demos=2, learner="bc", workers=1)
    p = est.probe(bc.resolved())
    assert p.update_s_per_sample == 0.0 and p.bc_s_per_sample > 0 and p.demo_frame_s > 0 and p.finish_s > 0


def _no_probe(monkeypatch) -> None:
    import hindex_rl.bench.estimate as estimate

    def refuse(cfg):
        raise AssertionError("probed: the budget check must come before anything that scales with the budget")

    monkeypatch.setattr(estimate, "probe", refuse)


def _ram_mb() -> float:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20


@pytest.mark.parametrize("budget", [["--trajectories", "1000000", "--horizon", "1000"],
                                    ["--trajectories", "4", "--horizon", "1000000000"]])  # fmt: skip
def test_a_budget_that_cannot_fit_is_refused_before_any_probe(budget, shared_data, tmp_path, monkeypatch,
                                                              capsys) -> None:  # fmt: skip
    # issue 43: `--trajectories 1000000 --horizon 1000 --dry-run` reached 24 GB in the probe and was killed
    _no_probe(monkeypatch)
    # an iteration's buffers alone, 3 x samples x (state 39 + action 28) float32, written out here
    samples = int(budget[1]) * int(budget[3])
    assert 3 * samples * (39 + 28) * 4 / 2**20 > _ram_mb()
    for dry in (["--dry-run"], []):
        argv = ["sweep", *dry, "--encoders", "state", "--tasks", "door", "--seeds", "0", "--protocol", "dapg",
                "--iterations", "3", "--workers", "1", *budget, "--no-report",
                "--out", str(tmp_path / "s")]  # fmt: skip
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        errors = [ln for ln in err if ln.startswith("error: ")]
        assert len(errors) == 1 and "of memory, this machine has" in errors[0] and "--horizon" in errors[0], err
        assert "from the settings alone; nothing ran" in errors[0]
        assert not (tmp_path / "s" / "door__state__s0").exists()


def test_a_sweep_warned_as_too_long_is_refused_unless_forced(shared_data, tmp_path, monkeypatch, capsys) -> None:
    # issue 43: a budget warned about ("81 days") still started
    import hindex_rl.bench.estimate as estimate
    import hindex_rl.bench.executors as executors
    import hindex_rl.bench.sweep as sweep

    monkeypatch.setattr(estimate, "probe", lambda cfg: _probe(step_s=0.01, rss_mb=100.0, feature_dim=39))
    monkeypatch.setattr(sweep, "check_simulation", lambda trials, strict: {})
    ran = []
    monkeypatch.setattr(executors, "run_local", lambda jobs, fn, on_done, **kw: ran.append(jobs))
    iterations, trajectories, horizon = 200000, 4, 100
    # the probe's rates written out: 1 s start, 0.01 s a step, no update cost; evaluations of 25 episodes
    wall = 1.0 + iterations * trajectories * horizon * 0.01 + (1 + iterations) * 25 * horizon * 0.01
    assert wall > 7 * 86400  # beyond a week
    base = ["sweep", "--encoders", "state", "--tasks", "door", "--seeds", "0", "--protocol", "dapg", "--workers", "1",
            "--iterations", str(iterations), "--trajectories", str(trajectories), "--horizon", str(horizon),
            "--demos", "expert", "--num-demos", "2", "--eval-episodes", "25", "--no-report", "--out",
            str(tmp_path / "s")]  # fmt: skip
    for dry in (["--dry-run"], []):
        assert main([*base, *dry]) == 2
        err = capsys.readouterr().err
        (line,) = [ln for ln in err.splitlines() if ln.startswith("error: ")]
        assert "predicted to take" in line and "pass --force to start it anyway" in line
        assert estimate._dur(wall) in line
    assert ran == []  # refused before launch
    assert main([*base, "--dry-run", "--force"]) == 0
    assert "warning: the sweep is predicted to take" in capsys.readouterr().err
    main([*base, "--force"])
    assert len(ran) == 1  # forced: it starts


def test_peak_memory_is_the_blocks_own_and_a_sweep_records_it(shared_data, tmp_path) -> None:
    import subprocess
    import sys

    # in a fresh interpreter: no worker processes of earlier tests in this one's process tree
    code = (
        "import numpy as np\n"
        "from hindex_rl.bench.estimate import PeakMemory, rss_tree_mb\n"
        "before = rss_tree_mb()\n"
        "with PeakMemory(every=60.0) as m:\n"  # no timed sample: the one on exit sees the array still held
        "    held = np.ones(400 * 2**20 // 8)\n"  # 400 MB, touched
        "    assert held[-1] == 1.0\n"
        "del held\n"
        "with PeakMemory(every=60.0) as later:\n"  # a second block does not carry the first one's peak
        "    pass\n"
        "print(before, m.peak_mb, later.peak_mb)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    before, peak, later = map(float, out.split())
    assert peak >= before + 300
    assert later < peak - 300
    # a sweep's trial records its peak, and the report sets it beside the prediction
    from hindex_rl.bench import SweepConfig, build_report, run_sweep

    tiny = TrainConfig.from_flat(demos="expert", num_demos=2, horizon=8, demo_steps=8, eval_episodes=1, bc_epochs=1)
    cfg = SweepConfig(encoders=("state",), tasks=("door",), seeds=("0",), protocol="bc", train=tiny)
    doc = json.loads(run_sweep(cfg, tmp_path / "s", progress=False).read_text())
    trial = doc["trials"]["door__state__s0"]
    assert trial["status"] == "done" and trial["peak_mem_mb"] > 50
    # the prediction is the probe's own process tree at its largest, not a child's ru_maxrss (which
    # counts the parent's pages at fork: the interpreter above held 400 MB and torch): within 30 %
    assert trial["estimate"]["peak_mem_mb"] == pytest.approx(trial["peak_mem_mb"], rel=0.3)
    build_report(tmp_path / "s")
    import csv

    with open(tmp_path / "s" / "report" / "cost.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert float(row["actual_peak_mem_mb"]) == trial["peak_mem_mb"]
    # where the time went, per phase (the trial's DONE.json), and the phase the prediction missed most
    from hindex_rl.trainer import PHASES

    assert set(trial["phases_s"]) == set(PHASES) and sum(trial["phases_s"].values()) <= trial["wall_s"]
    assert row["largest_phase_miss"].split()[0] in PHASES and "s predicted" in row["largest_phase_miss"]


def test_budget_checks_name_disk_memory_and_long_sweeps(tmp_path) -> None:
    from hindex_rl.bench.estimate import Estimate, check_budget

    def est(wall_s=10.0, mem=100.0, disk=1.0):
        return Estimate(wall_s=wall_s, peak_mem_mb=mem, disk_mb=disk, phases={})

    assert check_budget({"a": est(), "b": est()}, tmp_path, 2) == ([], [])
    refuse, _ = check_budget({"a": est(disk=1.49 * 2**40 / 2**20 * 1e3)}, tmp_path / "new" / "out")
    assert len(refuse) == 1 and "predicted to write" in refuse[0] and "TB" in refuse[0] and "free under" in refuse[0]
    refuse, _ = check_budget({"a": est(mem=1e12)}, tmp_path)
    assert len(refuse) == 1 and "of memory" in refuse[0]
    refuse, warn = check_budget({"door__state__s0": est(wall_s=2915 * 3600)}, tmp_path)
    assert refuse == [] and len(warn) == 1 and "121 days" in warn[0] and "door__state__s0" in warn[0]


@pytest.mark.parametrize(
    ("seconds", "text"),
    [(45, "45 s"), (750, "12.5 min"), (5 * 3600 + 18 * 60, "5.3 h"), (2915 * 3600, "121 days"),
     (454231 * 3600, "52 years"), (float("inf"), "?")],
)
def test_long_durations_read_as_a_person_would(seconds, text) -> None:
    from hindex_rl.bench.estimate import _dur
    from hindex_rl.progress import human_duration

    assert human_duration(seconds) == _dur(seconds) == text


def test_the_sweep_eta_scales_each_layout_by_its_own_finished_trials() -> None:
    from hindex_rl.bench.estimate import Estimate
    from hindex_rl.bench.sweep import _eta

    def est(w):
        return Estimate(wall_s=w, peak_mem_mb=1.0, disk_mb=1.0, phases={})

    trials = {"door__state__s0": {"status": "done", "wall_s": 60.0}, "door__state__s1": {"status": "pending"},
              "door__rrl__s0": {"status": "pending"}}  # fmt: skip
    estimates = {"door__state__s0": est(6.0), "door__state__s1": est(6.0), "door__rrl__s0": est(300.0)}
    layouts = {"door__state__s0": "state", "door__state__s1": "state", "door__rrl__s0": "rrl"}
    # state trials ran 10x their prediction: the state one left is 60 s; the rrl one keeps its 300 s
    assert _eta(trials, estimates, 60.0, 1, 2, 1, layouts) == "6.0 min"
