"""Demonstrations: loading, the restricted pickle reader, replay, video datasets, experts."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import torch

from hindex_repr.errors import UnsafeCheckpointError
from hindex_rl import demos
from hindex_rl.cli import main
from hindex_rl.demos.restricted_pickle import load_demo_pickle


def test_load_shared_demos(shared_data) -> None:
    human = demos.load("door", "human")
    assert len(human) == 25 and human.num_steps == 6729
    assert set(human[0].init_state) == {"door_body_pos", "qpos", "qvel"}
    for task, act in (("hammer", 26), ("pen", 24), ("relocate", 30)):
        ds = demos.load(task, "expert")
        assert len(ds) == 25 and ds[0].actions.shape[1] == act


def test_missing_demos_say_where_they_were_sought(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("HINDEX_DATA_DIR", raising=False)
    monkeypatch.setenv("HINDEX_DEXMV_ASSETS", str(tmp_path / "none"))
    # a DexMV task without its assets has no expert to generate demos from (Adroit's ship in the package)
    with pytest.raises(FileNotFoundError, match="hindex-rl demos generate"):
        demos.load("relocate_mug", "expert", data_dir=tmp_path)
    with pytest.raises(FileNotFoundError, match=r"no human demos for 'pen'.*download"):
        demos.load("pen", "human", data_dir=tmp_path, download=False)
    with pytest.raises(ValueError, match="unknown task"):
        demos.load("drawer")


def hand_dapg_like(n: int = 2) -> list[dict]:
    rng = np.random.default_rng(0)
    return [
        {
            "observations": rng.normal(size=(5, 39)),
            "actions": rng.normal(size=(5, 28)),
            "rewards": rng.normal(size=5),
            "init_state_dict": {
                "qpos": np.zeros(30),
                "qvel": np.zeros(30),
                "door_body_pos": np.array([-0.25, 0.3, 0.3]),
            },
        }
        for _ in range(n)
    ]


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_restricted_pickle_reads_arrays_and_refuses_code(tmp_path) -> None:
    good = tmp_path / "door-v0_demos.pickle"
    raw = hand_dapg_like()
    good.write_bytes(pickle.dumps(raw, protocol=2))
    back = load_demo_pickle(good)
    np.testing.assert_array_equal(back[1]["actions"], raw[1]["actions"])
    ds = demos.load("door", good)
    assert len(ds) == 2 and ds[0].observations.shape == (5, 39)

    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pickle"
    evil.write_bytes(pickle.dumps([{"observations": _Evil(marker)}]))
    with pytest.raises(UnsafeCheckpointError, match="refusing to unpickle"):
        load_demo_pickle(evil)
    assert not marker.exists()


def test_expert_demos_replay_exactly_and_succeed(shared_data) -> None:
    """Bit-exact under the MuJoCo that recorded them (4.0.1). MuJoCo 4.1 changes the last bits
    of some sums (~1e-17 on the first steps), and the contact-rich rollout amplifies them (up to
    ~0.8 on a coordinate by step 200), so across versions the check is: the first steps agree to
    1e-12 and the replay still meets the success rule."""
    import mujoco

    ds = demos.load("door", "expert")
    for d in ds.demos[:3]:
        ep = demos.replay("door", d, render=False)
        if mujoco.__version__ == "4.0.1":
            np.testing.assert_array_equal(ep.states[:-1], d.observations)
        np.testing.assert_allclose(ep.states[:5], d.observations[:5], rtol=0, atol=1e-12)
        assert ep.success and ep.goal.sum() > 25


def test_human_door_success_rule(shared_data) -> None:
    ds = demos.load("door", "human")
    ep_fail = demos.replay("door", ds[0], render=False)
    ep_ok = demos.replay("door", ds[11], render=False)
    assert not ep_fail.success and ep_fail.goal.sum() <= 25
    assert ep_ok.success and ep_ok.goal.sum() > 25


def test_video_dataset_roundtrip_and_cli(shared_data, tmp_path, rendering) -> None:
    out = tmp_path / "pen.npz"
    rc = main(
        [
            "demos",
            "render",
            "--task",
            "pen",
            "--source",
            "expert",
            "--episodes",
            "2",
            "--size",
            "64",
            "--out",
            str(out),
        ]
    )
    assert rc == 0 and out.with_suffix(".png").is_file()
    eps, meta = demos.load_videos(out)
    ds = demos.load("pen", "expert")
    assert len(eps) == 2 and meta["task"] == "pen" and meta["demo_sha256"] == ds.sha256
    assert eps[0].frames.shape == (len(ds[0]) + 1, 64, 64, 3)
    assert eps[0].proprio.shape == (len(ds[0]) + 1, 24)
    assert eps[0].success
    assert np.abs(eps[0].frames[-1].astype(int) - eps[0].frames[0]).mean() > 1  # the pen moved


def test_generate_keeps_successes_and_replays(shared_data, tmp_path) -> None:
    ds = demos.generate("door", 1, noise=True, seed=5, progress=False)
    assert len(ds) == 1
    path = demos.save_demos(ds, tmp_path / "door_expert_demos.npz")
    back = demos.load("door", path)
    ep = demos.replay("door", back[0], render=False)
    np.testing.assert_array_equal(ep.states[:-1], back[0].observations)
    assert ep.success


def test_expert_policy_matches_a_torch_forward(shared_data) -> None:
    pol = demos.ExpertPolicy.for_task("relocate")
    obs = np.random.default_rng(1).normal(size=39)
    x = (torch.tensor(obs, dtype=torch.float32) - torch.tensor(pol.in_shift)) / (torch.tensor(pol.in_scale) + 1e-8)
    for w, b in zip(pol.weights[:-1], pol.biases[:-1], strict=True):
        x = torch.tanh(torch.nn.functional.linear(x, torch.tensor(w), torch.tensor(b)))
    y = torch.nn.functional.linear(x, torch.tensor(pol.weights[-1]), torch.tensor(pol.biases[-1]))
    y = y * torch.tensor(pol.out_scale) + torch.tensor(pol.out_shift)
    np.testing.assert_allclose(pol.mean(obs), y.numpy(), rtol=1e-5, atol=1e-6)
