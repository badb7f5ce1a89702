"""TTP's ``penn_joint.pth``: the released stage-2 initialisation of everything but the trunk.

The release (YanjieZe/H-InDex ``scripts/train_stage2.sh``, ``tools/test_time_training.py``)
builds TTP's ``HumanIMMModel``, loads the whole of ``penn_joint.pth`` into it (strict; the file
may carry ``module.`` prefixes from ``DataParallel``) and then loads FrankMocap's
``main_encoder.*`` over the pose net's ResNet trunk. So the trunk always comes from the encoder
being adapted, and ``penn_joint.pth`` supplies the rest. Its keys, per ``lib/models/``:

==========================================  =========================================
``penn_joint.pth`` (``imm_joint_model.py``,  ``KeypointModel`` here
``pose_double_head_resnet.py``)
==========================================  =========================================
``pose_net.deconv_layers.{i}.*``             ``deconv.{i}.*`` (ConvT 0/3/6, BN 1/4/7)
``pose_net.final_layer_unsup.*``             ``heatmap.*`` (1x1 conv, 256 -> 30)
``image_encoder.layer{L}.{j}.*``             ``appearance_encoder.{6 (L-1) + j}.*``
``pose_encoder.layer{L}.{j}.*``              ``keypoint_encoder.{6 (L-1) + j}.*``
``image_renderer.layer{L}.{j}.*``            ``decoder.{7 (L-1) + j}.*``
``pose_net.{conv1,bn1,layer1-4}.*``          not used: the trunk is overwritten
``pose_net.{sup_query,mh_attn,sup_weight}``  not used: the supervised head (frozen, and
                                             outside the unsupervised loss)
==========================================  =========================================
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..cfg import Source
from ..errors import CheckpointLayoutError, ConfigError
from ..io import file_digest
from ..tensors import load_torch_checkpoint

PENN_JOINT = "ttp_penn_joint"
"""The cache name: ``$HINDEX_HOME/downloads/ttp_penn_joint/penn_joint.pth``."""

PENN_JOINT_SOURCES: tuple[Source, ...] = (
    Source(
        "manual",
        "https://drive.google.com/file/d/1vFB4_u21fA9qjQFReKvckTCyFL4K_yAi/view",  # H-InDex README, stage 2
        filename="penn_joint.pth",
    ),
)
"""Where ``penn_joint.pth`` is published (Google Drive: a manual download; no digest is published)."""

_UNUSED = re.compile(r"^pose_net\.(conv1|bn1|layer[1-4]|sup_query|mh_attn|sup_weight|final_layer)\.")
_ENCODER = re.compile(r"^(image_encoder|pose_encoder)\.layer([1-4])\.(\d+)\.(.+)$")
_RENDERER = re.compile(r"^image_renderer\.layer([1-4])\.(\d+)\.(.+)$")
_HEAD = {"pose_net.deconv_layers.": "deconv.", "pose_net.final_layer_unsup.": "heatmap."}


def ttp_checkpoint_filter(raw: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], list[str]]:
    """``penn_joint.pth``'s tensors in ``KeypointModel``'s names, and the keys left unused.

    Raises ``CheckpointLayoutError`` on a key that is neither mapped nor known to be unused
    (the file is not a TTP ``imm_joint_model`` state dict).
    """
    out: dict[str, torch.Tensor] = {}
    unused: list[str] = []
    strange: list[str] = []
    for key, value in raw.items():
        k = key.removeprefix("module.")
        if _UNUSED.match(k):
            unused.append(k)
        elif m := _ENCODER.match(k):
            prefix = "appearance_encoder" if m[1] == "image_encoder" else "keypoint_encoder"
            out[f"{prefix}.{6 * (int(m[2]) - 1) + int(m[3])}.{m[4]}"] = value
        elif m := _RENDERER.match(k):
            out[f"decoder.{7 * (int(m[1]) - 1) + int(m[2])}.{m[3]}"] = value
        elif head := next((p for p in _HEAD if k.startswith(p)), None):
            out[_HEAD[head] + k[len(head) :]] = value
        else:
            strange.append(key)
    if strange:
        raise CheckpointLayoutError(
            f"not a TTP imm_joint_model checkpoint: unexpected keys {strange[:4]}"
            f"{' ...' if len(strange) > 4 else ''}; expected pose_net.*, image_encoder.*, pose_encoder.*, "
            "image_renderer.* (TTP's penn_joint.pth)"
        )
    return out, unused


def head_state(model: nn.Module) -> dict[str, torch.Tensor]:
    """``model``'s state outside the trunk (what ``penn_joint.pth`` initialises)."""
    return {k: v for k, v in model.state_dict().items() if not k.startswith("trunk.")}


def load_head_init(model: nn.Module, head_init: str) -> dict[str, Any]:
    """Initialise ``model``'s head from ``head_init``: ``random`` (as built), ``penn_joint``
    (the cached/downloaded TTP file) or a path to a file in its layout. Returns the provenance
    recorded in ``config.json``. Every head tensor must be present with the same shape."""
    if head_init == "random":
        return {"head_init": "random"}
    if head_init == "penn_joint":
        from ..weights import fetch_file

        path, sha256 = fetch_file(PENN_JOINT, PENN_JOINT_SOURCES)
    else:
        path = Path(os.path.expanduser(head_init))
        if not path.is_file():
            raise ConfigError(
                f"head_init {head_init!r} is not a file; use 'random', 'penn_joint' or a path to a file in "
                "TTP penn_joint.pth's layout"
            )
        sha256 = file_digest(path)
    raw = load_torch_checkpoint(path)
    if isinstance(raw, dict) and isinstance(raw.get("state_dict"), dict):
        raw = raw["state_dict"]
    if not isinstance(raw, dict):
        raise CheckpointLayoutError(f"{path} holds a {type(raw).__name__}, not a state dict (TTP's penn_joint.pth)")
    mapped, unused = ttp_checkpoint_filter(raw)
    want = head_state(model)
    missing = sorted(set(want) - set(mapped))
    extra = sorted(set(mapped) - set(want))
    wrong = [f"{k}: file {tuple(mapped[k].shape)} vs model {tuple(want[k].shape)}"
             for k in sorted(set(want) & set(mapped)) if mapped[k].shape != want[k].shape]  # fmt: skip
    if missing or extra or wrong:
        raise CheckpointLayoutError(
            f"{path} does not fit this keypoint model: missing {missing[:3]}, unexpected {extra[:3]}, "
            f"shape mismatches {wrong[:3]}; penn_joint.pth needs a 2048-channel stride-32 trunk, 30 keypoints "
            "and base_channels 32 (the release's ResNet-50 setting)"
        )
    with torch.no_grad():
        for name, tensor in model.state_dict().items():
            if name in mapped:
                tensor.copy_(mapped[name])
    return {"head_init": head_init, "file": str(path), "sha256": sha256, "loaded": len(mapped), "unused": len(unused)}
