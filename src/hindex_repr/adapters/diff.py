"""Which tensors a stage-2 checkpoint changed relative to its stage-1 base.

The paper claims stage 2 adapts only BatchNorm affine parameters. Given the FrankMocap
trunk and a released H-InDex per-task checkpoint, this says exactly which tensors differ
and turns the difference into an adapter file, so anyone holding both files can check it.
"""

from __future__ import annotations

import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn
from torch.nn.modules.batchnorm import _BatchNorm

KINDS = ("bn_weight", "bn_bias", "bn_running_mean", "bn_running_var", "bn_num_batches", "conv_or_other")


@dataclass
class CheckpointDiff:
    """Per kind of tensor: which keys differ between base and stage 2."""

    changed: dict[str, list[str]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    """Tensors of each kind in the trunk."""
    changed_parameters: int = 0
    total_parameters: int = 0

    @property
    def only_bn_affine_params_changed(self) -> bool:
        return not self.changed.get("conv_or_other")

    @property
    def running_stats_changed(self) -> bool:
        return bool(self.changed.get("bn_running_mean") or self.changed.get("bn_running_var"))

    def summary(self) -> str:
        lines = [f"{'kind':<18} {'changed':>8} / {'tensors':<8}"]
        for kind in KINDS:
            lines.append(f"{kind:<18} {len(self.changed.get(kind, [])):>8} / {self.counts.get(kind, 0):<8}")
        frac = self.changed_parameters / max(self.total_parameters, 1)
        lines.append(
            f"changed parameters: {self.changed_parameters:,} of {self.total_parameters:,} ({100 * frac:.3f}%)"
        )
        verdict = (
            "only BatchNorm affine parameters differ"
            if self.only_bn_affine_params_changed
            else f"NON-BN tensors differ too, e.g. {self.changed['conv_or_other'][:5]}"
        )
        lines.append(verdict + ("; BN running statistics differ as well" if self.running_stats_changed else ""))
        return "\n".join(lines)


def classify_keys(trunk: nn.Module) -> dict[str, str]:
    """state-dict key -> kind, from the module each key belongs to."""
    kinds: dict[str, str] = {}
    modules = dict(trunk.named_modules())
    for key in trunk.state_dict():
        owner, _, leaf = key.rpartition(".")
        if isinstance(modules.get(owner), _BatchNorm):
            kinds[key] = {
                "weight": "bn_weight",
                "bias": "bn_bias",
                "running_mean": "bn_running_mean",
                "running_var": "bn_running_var",
            }.get(leaf, "bn_num_batches")
        else:
            kinds[key] = "conv_or_other"
    return kinds


def diff_state_dicts(trunk: nn.Module, base: dict[str, torch.Tensor], other: dict[str, torch.Tensor]) -> CheckpointDiff:
    """Compare two state dicts of ``trunk``'s architecture tensor by tensor (exact equality)."""
    kinds = classify_keys(trunk)
    diff = CheckpointDiff()
    params = {k for k, _ in trunk.named_parameters()}
    grouped: dict[str, list[str]] = defaultdict(list)
    for key, kind in kinds.items():
        diff.counts[kind] = diff.counts.get(kind, 0) + 1
        if key in params:
            diff.total_parameters += base[key].numel()
        if key not in base or key not in other:
            continue  # e.g. num_batches_tracked absent from an old file
        if not torch.equal(base[key], other[key]):
            grouped[kind].append(key)
            if key in params:
                diff.changed_parameters += base[key].numel()
    diff.changed = dict(grouped)
    return diff


def adapter_from_checkpoint(
    base: str | os.PathLike[str],
    stage2: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    base_encoder: str = "frankmocap_hand",
    stage2_encoder: str = "hindex",
    task: str | None = None,
) -> tuple[Path, CheckpointDiff]:
    """Turn a stage-2 checkpoint into an adapter over ``base``; report what differed.

    BN running statistics go into the adapter too when they differ from the base.
    """
    from ..load import get_entry
    from ..weights import strict_load, weights_from_file
    from .files import save_adapter

    b_entry, s_entry = get_entry(base_encoder), get_entry(stage2_encoder)
    b = weights_from_file(b_entry, base)
    s = weights_from_file(s_entry, stage2)
    trunk = b_entry.build(b_entry.cfg)
    strict_load(trunk, s.state_dict, what=str(stage2))
    full_base = b_entry.build(b_entry.cfg)
    strict_load(full_base, b.state_dict, what=str(base))
    diff = diff_state_dicts(trunk, full_base.state_dict(), trunk.state_dict())
    path = save_adapter(
        trunk,
        out,
        base=base_encoder,
        base_sha256=b.sha256,
        task=task,
        metadata={
            "converted_from": Path(stage2).name,
            "stage2_sha256": s.sha256,
            "non_bn_tensors_changed": len(diff.changed.get("conv_or_other", [])),
        },
        running_stats=diff.running_stats_changed,
    )
    return path, diff
