"""The cost model counts what the trainer does and times it the way a trial runs: evaluations as
the trainer schedules them, rates timed over a fixed span (the median call), state episodes as long
as the trial's, the trial's own demo replayed, an evaluation overlapped only where worker processes
run it, demo features the disk cache holds already; and each trial records where its time went."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from hindex_rl.config import TrainConfig


def _probe(**kw):
    from hindex_rl.bench.estimate import Probe

    base = {"start_s": 0.0, "step_s": 0.01, "demo_frame_s": 0.0, "update_s_per_sample": 0.0,
            "bc_s_per_sample": 0.0, "rss_mb": 100.0, "feature_dim": 39, "frame_bytes": 0, "probe_s": 1.0}  # fmt: skip
    return Probe(**{**base, **kw})


def _rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(("epochs", "every"), [(5, 5), (4, 2), (5, 2), (3, 0), (1, 1)])
def test_the_estimate_prices_the_evaluations_a_bc_run_makes(shared_data, tmp_path, epochs, every) -> None:
    """CortexBench's tiny sweep (5 epochs, an evaluation every 5) was priced at two evaluations and
    made one: the count is the run's own rows, one per evaluation."""
    from hindex_rl.bench.estimate import estimate
    from hindex_rl.trainer import train

    cfg = TrainConfig.from_flat(task="door", obs="state", demos="expert", num_demos=1, demo_steps=10,
                                learner="bc", bc_epochs=epochs, bc_eval_every=every, eval_episodes=1, horizon=5,
                                workers=1)  # fmt: skip
    train(cfg, tmp_path / "run", progress=False)
    evaluations = len(_rows(tmp_path / "run" / "metrics.csv"))
    # one evaluation: 1 episode x 5 steps x 10 ms
    assert estimate(cfg.resolved(), _probe()).phases["eval"] == pytest.approx(evaluations * 5 * 0.01)


def test_a_release_timed_dapg_trial_is_priced_at_the_releases_evaluation_after_bc() -> None:
    from hindex_rl.bench.estimate import estimate
    from hindex_rl.trainer import RELEASE_BC_EVAL

    cfg = TrainConfig.from_flat(task="door", obs="encoder:rrl", learner="dapg", iterations=2, eval_episodes=3,
                                horizon=10, momentum=0.1, ema_updates="release", ema_streams=2, workers=4,
                                env_groups=2).resolved()  # fmt: skip
    one = 3 * 10 * 0.01
    # each of its episodes is a round of a group's 2 worlds (one real, one padding), at 10 ms per world-step
    assert estimate(cfg, _probe()).phases["eval"] == pytest.approx(RELEASE_BC_EVAL * 10 * 2 * 0.01 + 2 * one)
    paused = cfg.replace(ema_updates="paused")
    assert estimate(paused, _probe()).phases["eval"] == pytest.approx(3 * one)


def test_a_rate_is_the_median_call_of_a_fixed_span(monkeypatch) -> None:
    """Calls of 0.1, 0.3 and 0.3 s: the median (0.3), not the fastest; calls go on until they add up
    to the span (ten of 0.05 s for 0.25 s: six timed calls after the untimed one)."""
    from hindex_rl.bench import estimate as est

    clock = [0.0]
    durations = iter([9.0, 0.1, 0.3, 0.3, 0.3])
    monkeypatch.setattr(est.time, "perf_counter", lambda: clock[0])

    def call() -> None:
        clock[0] += next(durations)

    assert est._warm_seconds(call, min_s=0.25) == pytest.approx(0.3)
    calls = []

    def short() -> None:
        calls.append(1)
        clock[0] += 0.05

    assert est._warm_seconds(short, min_s=0.25) == pytest.approx(0.05)
    assert len(calls) == 1 + 5  # 5 x 0.05 s reach the span


def test_a_state_probe_samples_episodes_as_long_as_the_trials_and_replays_its_demo(shared_data, monkeypatch) -> None:
    from hindex_rl import demos as demo_lib
    from hindex_rl import sampler as sampler_mod
    from hindex_rl.bench import estimate as est

    lengths, replayed = [], []
    real_sampler, real_replay = sampler_mod.Sampler, demo_lib.replay

    class Spy(real_sampler):
        def __init__(self, *a, env_kwargs=None, **k):
            lengths.append(env_kwargs["max_episode_steps"])
            super().__init__(*a, env_kwargs=env_kwargs, **k)

    def replay(spec, demo, **k):
        replayed.append(len(demo.actions))
        return real_replay(spec, demo, **k)

    batches = []
    real_sample = real_sampler.sample

    def sample(self, policy, seeds, **k):
        batches.append(len(seeds))
        return real_sample(self, policy, seeds, **k)

    monkeypatch.setattr(real_sampler, "sample", sample)
    monkeypatch.setattr(sampler_mod, "Sampler", Spy)
    monkeypatch.setattr(demo_lib, "replay", replay)
    cfg = TrainConfig.from_flat(task="door", obs="state", demos="human", num_demos=2, learner="bc", workers=1,
                                horizon=150)  # fmt: skip
    p = est.probe(cfg.resolved())
    # the trial's 150-step episodes (one reset each), not 40-step ones; its human demo's first 200 steps
    assert lengths == [150] and replayed and set(replayed) == {200}
    assert p.demo_load_s > 0 and p.demo_frame_s > 0
    short = est.probe(cfg.replace(horizon=12).resolved())
    assert lengths[-1] == 12 and short.step_s > 0
    # as many episodes as the trial samples at once, in whole rounds per worker: a DAPG trial's 10
    # trajectories on 3 workers are timed as 12 episodes; a BC trial's 4 evaluation episodes as 6
    batches.clear()
    est.probe(cfg.replace(learner="dapg", workers=3, trajectories=10, eval_episodes=4).resolved())
    assert batches[0] == 3 and set(batches[1:]) == {12}
    batches.clear()
    est.probe(cfg.replace(workers=3, trajectories=10, eval_episodes=4).resolved())
    assert batches[0] == 3 and set(batches[1:]) == {6}


@pytest.mark.parametrize(("workers", "overlaps"), [(1, False), (2, True)])
def test_an_evaluation_overlaps_the_value_fit_only_where_worker_processes_run_it(shared_data, workers,
                                                                                  overlaps) -> None:  # fmt: skip
    """One worker rolls out in the trainer's process as the evaluation is submitted: nothing runs
    beside the value fit, so none of the evaluation is hidden."""
    from hindex_rl.bench import estimate as est

    cfg = TrainConfig.from_flat(task="door", obs="state", demos="expert", num_demos=1, learner="dapg", workers=workers,
                                trajectories=2, horizon=10)  # fmt: skip
    assert est.probe(cfg.resolved()).eval_overlaps is overlaps


def test_a_run_records_where_its_time_went(shared_data, tmp_path) -> None:
    import time

    from hindex_rl.trainer import PHASES, train

    cfg = TrainConfig.from_flat(task="door", obs="state", demos="expert", num_demos=1, demo_steps=10,
                                learner="dapg", iterations=2, trajectories=2, horizon=5, eval_episodes=1, bc_epochs=2,
                                workers=1)  # fmt: skip
    t0 = time.perf_counter()
    train(cfg, tmp_path / "run", progress=False)
    wall = time.perf_counter() - t0
    phases = json.loads((tmp_path / "run" / "DONE.json").read_text())["phases_s"]
    assert set(phases) == set(PHASES)
    assert all(v >= 0 for v in phases.values()) and sum(phases.values()) <= wall
    assert phases["rl"] > 0 and phases["eval"] > 0 and phases["demos"] > 0 and phases["save"] > 0
    # the evaluations' seconds are the metrics' t_eval, whatever process ran them
    rows = _rows(tmp_path / "run" / "metrics.csv")
    assert phases["eval"] == pytest.approx(sum(float(r["t_eval"]) for r in rows), abs=2e-3)


def test_the_estimate_knows_demo_features_an_earlier_run_cached(shared_data, rendering, tmp_path,
                                                                 monkeypatch) -> None:  # fmt: skip
    """A sweep re-run (other seeds, a resumed one) reads its demo features from the disk cache: it is
    not priced at rendering and encoding them again, until the entry is deleted."""
    from hindex_rl.bench import estimate as est
    from hindex_rl.demo_cache import demo_features_cached
    from hindex_rl.trainer import train

    cfg = TrainConfig.from_flat(task="door", obs="encoder:rrl", weights="random", demos="expert", num_demos=1,
                                demo_steps=4, horizon=4, size=48, learner="bc", bc_epochs=1, eval_episodes=1,
                                workers=1)  # fmt: skip
    assert not demo_features_cached(cfg.resolved())
    train(cfg, tmp_path / "run", progress=False)
    assert demo_features_cached(cfg.resolved())
    assert demo_features_cached(cfg.replace(seed=7).resolved())  # another seed reads the same entry
    assert not demo_features_cached(cfg.replace(size=64).resolved())  # other frames: another entry

    class T:  # what estimate_trials reads of a sweep's trial
        name = "door__rrl__s0"
        config = cfg

    monkeypatch.setattr(est, "probe", lambda c: _probe(demo_frame_s=1.0, demo_load_s=0.5, frame_bytes=2**20))
    cached = est.estimate_trials([T()], in_process=False)[T.name]  # priced apart from this process's size
    assert cached.phases["demos"] == pytest.approx(0.5)  # the file read alone
    cache = tmp_path / "hindex_home" / "features"
    (record,) = (cache / "by-config").glob("*.json")
    (cache / json.loads(record.read_text())["entry"]).unlink()
    assert not demo_features_cached(cfg.resolved())
    rendered = est.estimate_trials([T()], in_process=False)[T.name]
    assert rendered.phases["demos"] == pytest.approx(0.5 + 4 * 1.0)
    # and only a trial that renders holds its 4 demo frames (1 MB each) before encoding them
    assert rendered.peak_mem_mb - cached.peak_mem_mb == pytest.approx(4.0)


def test_expert_demos_a_sweep_must_generate_are_priced_once(tmp_path, monkeypatch) -> None:
    """Without a demo file on disk, the first trial of a sweep generates it (25 door rollouts of
    200 steps, a floor: failed attempts are rolled out too); the trials after it read it."""
    from hindex_rl.bench import estimate as est

    monkeypatch.setenv("HINDEX_DATA_DIR", str(tmp_path / "no-demos-here"))
    cfg = TrainConfig.from_flat(task="door", obs="state", demos="expert", learner="bc", workers=1, horizon=10)
    p = est.probe(cfg.resolved())
    assert p.demo_gen_s_per_step > 0 and p.demo_load_s > 0  # the replay env's making, not a file read
    assert not (tmp_path / "hindex_home" / "data").exists() or not any((tmp_path / "hindex_home" / "data").iterdir())

    class T:
        def __init__(self, seed: int) -> None:
            self.name, self.config = f"door__state__s{seed}", cfg.replace(seed=seed)

    monkeypatch.setattr(est, "probe", lambda c: p)
    both = est.estimate_trials([T(0), T(1)])
    first, later = (both[n].phases["demos"] for n in ("door__state__s0", "door__state__s1"))
    assert first - later == pytest.approx(25 * 200 * p.demo_gen_s_per_step)


def test_a_finished_run_hands_the_memory_it_kept_back() -> None:
    """``keep_freed_memory`` keeps freed heap blocks for the next iteration; a run's end returns them,
    so the next trial of a sequential sweep starts from what it needs. In a fresh interpreter: 400 MB
    of 4 MB blocks (below the mmap threshold: heap) freed stay resident until released."""
    import subprocess
    import sys

    code = (
        "import gc, resource, numpy as np\n"
        "from hindex_rl.allocator import keep_freed_memory, release_freed_memory\n"
        "rss = lambda: int(open('/proc/self/statm').read().split()[1]) * resource.getpagesize() / 2**20\n"
        "if not keep_freed_memory(): raise SystemExit(3)\n"
        "blocks = [np.ones(2**19) for _ in range(100)]\n"
        "full = rss(); del blocks; gc.collect(); kept = rss()\n"
        "release_freed_memory(); print(full, kept, rss())\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if run.returncode == 3:
        pytest.skip("not glibc: no mallopt")
    full, kept, released = map(float, run.stdout.split())
    assert kept > full - 50  # kept for reuse: freeing alone returns nothing
    assert released < kept - 350  # handed back


def test_a_trial_in_the_sweeps_process_is_priced_from_what_that_process_holds() -> None:
    """A sequential sweep runs its trials in its own process, which after probing every layout
    holds more than the first probe left behind: the trial adds what its probe held beyond that
    (door's state trials held 1.2 GB where their probe, the sweep's first, had peaked at 0.98 GB)."""
    from hindex_rl.bench.estimate import estimate

    cfg = TrainConfig.from_flat(task="door", obs="state", demos="expert", learner="bc", num_demos=1).resolved()
    p = _probe(rss_mb=1000.0, rest_mb=900.0)
    alone = estimate(cfg, p).peak_mem_mb
    assert estimate(cfg, p, launch_mb=1200.0).peak_mem_mb == pytest.approx(alone + 300.0)  # 1200 + 100, not 1000
    assert estimate(cfg, p, launch_mb=500.0).peak_mem_mb == pytest.approx(alone)  # never below the probe's own peak


def test_a_file_rewritten_at_the_same_path_names_another_cache_entry(tmp_path) -> None:
    """A stage-2 adapter retrained in place (or a regenerated demo file) changes the demo features:
    the record naming the old entry must not claim the new config is cached."""
    import os

    from hindex_rl.demo_cache import demo_cache_alias

    demos = tmp_path / "mine.npz"
    demos.write_bytes(b"one")
    cfg = TrainConfig.from_flat(task="door", obs="encoder:rrl", demos=str(demos)).resolved()
    before = demo_cache_alias(cfg)
    assert before == demo_cache_alias(cfg) and before is not None
    demos.write_bytes(b"another")
    os.utime(demos, ns=(1, 2))
    assert demo_cache_alias(cfg) != before
    assert demo_cache_alias(cfg.replace(obs="state")) is None  # a state trial reads no feature cache


def test_a_demo_file_that_cannot_be_read_fails_its_trial_not_the_sweeps_estimate(shared_data, tmp_path) -> None:
    from hindex_rl.bench import estimate as est

    bad = tmp_path / "bad.npz"
    np.savez(bad, num_demos=np.array(1), act_0=np.zeros((5, 28), np.float32))  # actions, no observations
    cfg = TrainConfig.from_flat(task="door", obs="state", demos=str(bad), learner="bc", workers=1, horizon=10)
    p = est.probe(cfg.resolved())
    assert p.step_s > 0 and p.demo_load_s == 0.0


def test_each_seeds_release_demo_file_is_priced_at_generation_only_where_missing(tmp_path, monkeypatch) -> None:
    """The release's construction has a demo file per seed: a seed whose file is on disk reads it,
    the others generate theirs (once each)."""
    from hindex_rl.bench import estimate as est
    from hindex_rl.demos.experts import release_demos_path
    from hindex_rl.tasks import get_task

    cfg = TrainConfig.from_flat(task="door", obs="state", demos="expert", demo_construction="release", num_demos=2,
                                learner="bc", workers=1)  # fmt: skip
    path = release_demos_path(get_task("door"), 0, 2)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, num_demos=np.array(2), act_0=np.zeros((200, 28)), act_1=np.zeros((200, 28)))

    class T:
        def __init__(self, seed: int) -> None:
            self.name, self.config = f"door__state__s{seed}", cfg.replace(seed=seed)

    monkeypatch.setattr(est, "probe", lambda c: _probe(demo_gen_s_per_step=0.001))
    got = est.estimate_trials([T(0), T(1)])
    gen = est.generated_steps(cfg.resolved()) * 0.001
    assert gen > 0
    base = est.estimate(cfg.resolved(), _probe(), demos_generated=True).phases["demos"]
    assert got["door__state__s0"].phases["demos"] == pytest.approx(base)  # on disk: read
    assert got["door__state__s1"].phases["demos"] == pytest.approx(base + gen)  # missing: generated
