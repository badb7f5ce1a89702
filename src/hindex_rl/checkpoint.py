"""Run checkpoints: one safetensors file (tensors + JSON state in its header), written atomically.

Holds the policy, value baseline and its optimiser, adaptive encoder state (EMA-BN
statistics), RNG states and the iteration, so ``--resume`` continues bit-for-bit.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from hindex_repr.serialization import atomic_write_json, read_safetensors, save_safetensors_atomic

FORMAT = "rl-checkpoint"


def save(path: Path, tensors: dict[str, torch.Tensor], state: dict[str, Any]) -> Path:
    """Write tensors + JSON state atomically, plus a readable ``.json`` copy of the state."""
    save_safetensors_atomic(path, tensors, {"hindex.format": FORMAT, "state": json.dumps(state)})
    atomic_write_json(path.with_suffix(".json"), state)
    return path


def load(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors, meta = read_safetensors(path)
    if meta.get("hindex.format") != FORMAT:
        raise ValueError(f"{path} is not a hindex RL checkpoint")
    return tensors, json.loads(meta["state"])
