"""Preprocessing equals each upstream's torchvision recipe and rejects bad input clearly."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torchvision.transforms as T

from hindex_repr import load_encoder
from hindex_repr.cfg import IMAGENET_MEAN, IMAGENET_STD


def known_image(h: int = 300, w: int = 400) -> np.ndarray:
    """A deterministic RGB test card: gradients plus a few hard edges."""
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([(xx * 255 // (w - 1)), (yy * 255 // (h - 1)), ((xx // 25 + yy // 25) % 2) * 255], axis=-1)
    img[100:140, 150:260] = (250, 10, 40)
    return img.astype(np.uint8)


RECIPES = {
    # name: upstream torchvision pipeline on a [0, 1] CHW tensor
    "rrl": T.Compose([T.Resize(256), T.CenterCrop(224), T.Normalize(IMAGENET_MEAN, IMAGENET_STD)]),
    "r3m": T.Compose([T.Resize(256), T.CenterCrop(224), T.Normalize(IMAGENET_MEAN, IMAGENET_STD)]),
    "vc1": T.Compose(
        [
            T.Resize(256, interpolation=T.InterpolationMode.BICUBIC),
            T.CenterCrop(224),
            T.Normalize(IMAGENET_MEAN, IMAGENET_STD),
        ]
    ),
    "mvp": T.Compose([T.Resize(256), T.CenterCrop(224), T.Normalize(IMAGENET_MEAN, IMAGENET_STD)]),
    "frankmocap_hand": T.Compose([T.Resize(256), T.CenterCrop(224)]),
    "hindex": T.Compose([T.Resize(256), T.CenterCrop(224)]),
}


@pytest.mark.parametrize("name", list(RECIPES))
def test_preprocess_matches_upstream_recipe(name) -> None:
    enc = load_encoder(name, weights=None)
    img = known_image()
    expected = RECIPES[name](T.functional.to_tensor(img)).unsqueeze(0)
    got = enc.preprocess(img)
    assert got.shape == (1, 3, 224, 224) and got.dtype == torch.float32
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)


def test_hand_encoders_are_not_normalised() -> None:
    x = load_encoder("hindex", weights=None).preprocess(known_image())
    normalised = load_encoder("rrl", weights=None).preprocess(known_image())
    assert float(x.min()) >= -1e-5 and float(x.max()) <= 1 + 1e-5
    assert float(normalised.min()) < -1.5  # ImageNet mean/std would push black below -1.5


def test_layouts_and_dtypes_agree() -> None:
    enc = load_encoder("rrl", weights=None)
    img = np.stack([known_image(), known_image()[::-1].copy()])
    nhwc_u8 = enc.preprocess(img)
    nchw_u8 = enc.preprocess(torch.from_numpy(img).permute(0, 3, 1, 2))
    nchw_f = enc.preprocess(torch.from_numpy(img).permute(0, 3, 1, 2).float() / 255)
    nhwc_np_f = enc.preprocess(img.astype(np.float32) / 255)
    for other in (nchw_u8, nchw_f, nhwc_np_f):
        torch.testing.assert_close(nhwc_u8, other, rtol=0, atol=1e-6)
    single_chw = enc.preprocess(torch.from_numpy(img[1]).permute(2, 0, 1))
    torch.testing.assert_close(single_chw[0], nhwc_u8[1], rtol=0, atol=1e-6)


def test_square_render_is_only_cropped() -> None:
    """256x256 env renders: resize is a no-op, the crop takes pixels 16..240 exactly."""
    img = np.random.default_rng(0).integers(0, 256, (256, 256, 3), dtype=np.uint8)
    x = load_encoder("frankmocap_hand", weights=None).preprocess(img)
    expected = torch.from_numpy(img[16:240, 16:240]).permute(2, 0, 1).float() / 255
    torch.testing.assert_close(x[0], expected, rtol=0, atol=0)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((4, 4), np.uint8), "ndim"),
        (np.zeros((1, 2, 32, 32, 3), np.uint8), "ndim"),
        (np.zeros((2, 32, 32, 4), np.uint8), "size 3"),
        (np.zeros((2, 32, 32, 3), np.int32), "dtype"),
        (np.zeros((0, 32, 32, 3), np.uint8), "empty"),
        (torch.full((1, 3, 8, 8), float("nan")), "NaN"),
        (torch.full((1, 3, 8, 8), 255.0), r"\[0, 1\]"),
        (torch.zeros((1, 3, 8, 8), dtype=torch.int64), "dtype"),
        ([[1, 2, 3]], "list"),
    ],
)
def test_bad_input_is_rejected_with_a_message(bad, match) -> None:
    enc = load_encoder("rrl", weights=None)
    with pytest.raises(ValueError, match=match) as err:
        enc.preprocess(bad)
    assert "accepted" in str(err.value) or "divide" in str(err.value) or "channels" in str(err.value)


def test_ambiguous_layout_needs_explicit_choice() -> None:
    enc = load_encoder("rrl", weights=None)
    x = torch.rand(2, 3, 16, 3)
    with pytest.raises(ValueError, match="layout="):
        enc.preprocess(x)
    assert enc.preprocess(x, layout="NCHW").shape == (2, 3, 224, 224)
