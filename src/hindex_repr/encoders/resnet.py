"""ResNet encoders: rrl (ImageNet), r3m (Ego4D), frankmocap_hand (stage 1) and hindex (stage 2),
all on torchvision's ResNet-50 trunk (``fc`` = Identity, 2048-d pooled output), and rrl34 (the
ImageNet ResNet-34 of RRL's own runs, 512-d). They differ only in where the weights come from and
how the upstream file lays them out.
"""

from __future__ import annotations

from typing import Any

import torch
import torchvision
from torch import nn

from ..cfg import EncoderCfg, PreprocessCfg, Source
from ..errors import CheckpointLayoutError
from ..registry import register_encoder
from .keys import select, strip_module_prefix, unwrap

TRUNK_MODULES = ("conv1.", "bn1.", "layer1.", "layer2.", "layer3.", "layer4.")

# H-InDex feeds its hand trunk RGB in [0, 1] with no mean/std normalisation
# (stage3_RL/rrl/representations/hindex_encoder.py: Resize(256), CenterCrop(224) only).
HAND_PREPROCESS = PreprocessCfg(resize=256, crop=224, mean=None, std=None)
FRANKMOCAP_URL = "https://dl.fbaipublicfiles.com/eft/fairmocap_data/hand_module/checkpoints_best/pose_shape_best.pth"


def build_resnet_trunk(cfg: EncoderCfg) -> nn.Module:
    """torchvision's ResNet of ``cfg.architecture`` (resnet50, resnet34) with the classifier removed
    (outputs the pooled feature: 2048-d, 512-d)."""
    net = getattr(torchvision.models, cfg.architecture)(weights=None)
    net.fc = nn.Identity()
    return net


# --- rrl ---------------------------------------------------------------------------------


def filter_torchvision(obj: Any) -> dict[str, torch.Tensor]:
    """torchvision ``resnet50-0676ba61.pth``: a bare state dict; the ImageNet ``fc`` is dropped."""
    sd = unwrap(obj, ("state_dict",), what="torchvision ResNet-50 checkpoint")
    return select(sd, keep=TRUNK_MODULES, drop=("fc.",), what="torchvision ResNet-50 checkpoint")


RRL = EncoderCfg(
    name="rrl",
    architecture="resnet50",
    feature_dim=2048,
    input_size=224,
    sources=(Source("url", "https://download.pytorch.org/models/resnet50-0676ba61.pth", sha256="0676ba61"),),
    license="BSD-3-Clause (torchvision weights; ImageNet terms of use apply)",
    paper="Shah & Kumar, RRL: Resnet as representation for Reinforcement Learning, ICML 2021",
    spatial=True,
    notes="torchvision IMAGENET1K_V1 weights (not V2/DEFAULT), as RRL used them.",
)
register_encoder(RRL, filter_torchvision, aliases=("imagenet", "resnet50"))(build_resnet_trunk)


RRL34 = EncoderCfg(
    name="rrl34",
    architecture="resnet34",
    feature_dim=512,
    input_size=224,
    sources=(Source("url", "https://download.pytorch.org/models/resnet34-b627a593.pth", sha256="b627a593"),),
    license="BSD-3-Clause (torchvision weights; ImageNet terms of use apply)",
    paper="Shah & Kumar, RRL: Resnet as representation for Reinforcement Learning, ICML 2021",
    spatial=True,
    notes=(
        "torchvision IMAGENET1K_V1 ResNet-34: the encoder of RRL's committed runs "
        "(experiment_logs/RRL/*/job_config.json: encoder_type resnet34), for like-for-like "
        "comparisons with RRL's logs; H-InDex's 'RRL' baseline is the ResNet-50 `rrl`."
    ),
)
register_encoder(RRL34, filter_torchvision, aliases=("resnet34",))(build_resnet_trunk)


# --- r3m ---------------------------------------------------------------------------------


def filter_r3m(obj: Any) -> dict[str, torch.Tensor]:
    """R3M: ``{'r3m': {'module.convnet.*', 'module.lang_enc.*', 'module.lang_rew.*'}}``.

    The Hugging Face copy stores the same tensors without the wrapper; whatever prefix
    precedes ``convnet.`` (``module.``, none) is removed, the language heads are dropped.
    """
    sd = unwrap(obj, ("r3m", "state_dict", "model"), what="R3M checkpoint")
    conv_keys = [k for k in sd if "convnet." in k]
    if not conv_keys:
        raise CheckpointLayoutError(f"R3M checkpoint: no 'convnet.' keys found (first keys: {list(sd)[:6]})")
    prefix = conv_keys[0][: conv_keys[0].index("convnet.")]
    sd = {k[len(prefix) :] if k.startswith(prefix) else k: v for k, v in sd.items()}
    return select(
        sd,
        keep=tuple("convnet." + m for m in TRUNK_MODULES),
        drop=("lang_enc.", "lang_rew.", "convnet.fc."),
        strip="convnet.",
        what="R3M checkpoint",
    )


R3M = EncoderCfg(
    name="r3m",
    architecture="resnet50",
    feature_dim=2048,
    input_size=224,
    sources=(
        Source(
            "hub",
            "surajnair/r3m-50",
            filename="pytorch_model.bin",
            sha256="eb7cfd6b5309310738e47da21091faa38c361f6581ce62cd5247eb5b1a14da8a",
        ),
        Source(
            "manual",
            "https://drive.google.com/uc?id=1Xu0ssuG0N1zjZS54wmWzJ7-nb0-7XzbA",
            filename="model.pt",
            md5="aa8e41a52670aaacbafe8e4532052d15",
        ),
    ),
    license="MIT",
    paper="Nair et al., R3M: A Universal Visual Representation for Robot Manipulation, CoRL 2022",
    spatial=True,
    notes=(
        "Upstream R3M.forward takes [0, 255] images and divides by 255 before ImageNet "
        "normalisation; H-InDex calls the convnet directly on normalised [0, 1] input. Both "
        "are the same computation, which preprocess() performs."
    ),
)
register_encoder(R3M, filter_r3m)(build_resnet_trunk)


# --- frankmocap_hand (H-InDex stage 1) ------------------------------------------------------


def filter_frankmocap(obj: Any) -> dict[str, torch.Tensor]:
    """FrankMocap hand module ``pose_shape_best.pth``: keep ``main_encoder.*`` minus ``fc1``."""
    sd = strip_module_prefix(unwrap(obj, ("state_dict", "model"), what="FrankMocap checkpoint"))
    return select(
        sd,
        keep=tuple("main_encoder." + m for m in TRUNK_MODULES),
        drop=("main_encoder.fc1.", "feat_encoder.", "regressor."),
        strip="main_encoder.",
        what="FrankMocap hand checkpoint",
    )


FRANKMOCAP_HAND = EncoderCfg(
    name="frankmocap_hand",
    architecture="resnet50",
    feature_dim=2048,
    input_size=224,
    sources=(Source("url", FRANKMOCAP_URL),),
    license="CC-BY-NC-4.0",
    paper="Rong et al., FrankMocap, ICCVW 2021 (3D hand pose module); H-InDex stage 1",
    preprocess=HAND_PREPROCESS,
    spatial=True,
    notes="H-InDex's stage-1 representation; fed RGB in [0, 1] without mean/std.",
)
register_encoder(FRANKMOCAP_HAND, filter_frankmocap, aliases=("frankmocap",))(build_resnet_trunk)


# --- hindex (H-InDex stage 2 per-task checkpoints) -----------------------------------------


def filter_hindex(obj: Any) -> dict[str, torch.Tensor]:
    """H-InDex stage-2 ``{task}.pth``: a DataParallel dict of the whole keypoint model.

    Keeps ``module.pose_net.{conv1,bn1,layer1..4}.*``; drops the deconvolution head,
    keypoint layers, attention modules and every non-``pose_net`` module.
    """
    sd = strip_module_prefix(unwrap(obj, ("state_dict", "model"), what="H-InDex checkpoint"))
    out = select(
        sd,
        keep=tuple("pose_net." + m for m in TRUNK_MODULES),
        drop=("",),
        strip="pose_net.",
        what="H-InDex stage-2 checkpoint",
    )
    if not out:
        raise CheckpointLayoutError(
            "H-InDex stage-2 checkpoint: no 'module.pose_net.{conv1,bn1,layer1..4}' keys found "
            f"(first keys: {list(sd)[:6]}); is this the per-task file from the H-InDex release?"
        )
    return out


HINDEX = EncoderCfg(
    name="hindex",
    architecture="resnet50",
    feature_dim=2048,
    input_size=224,
    sources=(
        Source(
            "manual",
            "https://drive.google.com/file/d/1TPCAnZMOcgErMruZ45R8MAg7b4iWu5DT/view",
            filename="{task}.pth",
        ),
    ),
    license="MIT (H-InDex code); weights derive from FrankMocap (CC-BY-NC-4.0)",
    paper="Ze et al., H-InDex: Visual RL with Hand-Informed Representations, NeurIPS 2023",
    preprocess=HAND_PREPROCESS,
    adapter_base="frankmocap_hand",
    spatial=True,
    notes=(
        "Per-task stage-2 weights: the FrankMocap trunk with adapted BatchNorm affine "
        "parameters. Load with weights=<{task}.pth from the H-InDex release>, or compose "
        "frankmocap_hand with a stage-2 adapter file."
    ),
)
register_encoder(HINDEX, filter_hindex, aliases=("h-index",))(build_resnet_trunk)
