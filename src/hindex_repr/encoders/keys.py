"""State-dict key surgery shared by the per-family checkpoint filters."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import torch

from ..errors import CheckpointLayoutError


def unwrap(obj: Any, wrappers: Iterable[str], *, what: str) -> dict[str, torch.Tensor]:
    """Return the tensor dict inside ``obj``, descending through known wrapper keys.

    Upstream checkpoints nest their weights differently (``{'model': ...}``,
    ``{'r3m': ...}``, or a bare state dict); this accepts each of ``wrappers`` at any depth.
    """
    wrappers = tuple(wrappers)
    while isinstance(obj, Mapping):
        if obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
            return dict(obj)
        inner = next((obj[w] for w in wrappers if w in obj), None)
        if inner is None:
            keys = ", ".join(map(str, list(obj)[:12]))
            raise CheckpointLayoutError(
                f"{what}: expected a state dict or a dict wrapping one under "
                f"{' / '.join(repr(w) for w in wrappers) or 'no key'}; found keys: {keys}"
            )
        obj = inner
    raise CheckpointLayoutError(f"{what}: expected a dict of tensors, got {type(obj).__name__}")


def select(
    sd: Mapping[str, torch.Tensor],
    *,
    keep: Iterable[str],
    drop: Iterable[str] = (),
    what: str,
    strip: str = "",
) -> dict[str, torch.Tensor]:
    """Keep keys starting with one of ``keep`` (minus ``strip``); skip keys starting with ``drop``.

    Any key matched by neither is an error listing them: a file of the wrong family
    fails loudly instead of loading half its weights.
    """
    keep, drop = tuple(keep), tuple(drop)
    out: dict[str, torch.Tensor] = {}
    stray = []
    for key, value in sd.items():
        if key.startswith(keep):
            out[key[len(strip) :] if strip and key.startswith(strip) else key] = value
        elif key.startswith(drop):
            continue
        else:
            stray.append(key)
    if stray:
        raise CheckpointLayoutError(
            f"{what}: {len(stray)} unexpected keys for this layout, e.g. {stray[:8]}; "
            f"expected keys under {list(keep)} (ignored: {list(drop)})"
        )
    return out


def strip_module_prefix(sd: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Remove a DataParallel ``module.`` prefix if every key carries it."""
    if sd and all(k.startswith("module.") for k in sd):
        return {k[len("module.") :]: v for k, v in sd.items()}
    return dict(sd)
