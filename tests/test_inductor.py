"""The inductor backend (torch.compile) against the torch reference: EMA-BN exactly, frozen, errors."""

from __future__ import annotations

import shutil

import pytest
import torch

from hindex_repr import load_encoder
from hindex_repr.adapters import convert_to_ema_bn, ema_bn_layers, ema_bn_paused, revert_ema_bn
from hindex_repr.backends import accelerate
from hindex_repr.errors import ConfigError

from .upstream_layouts import randomise_bn

needs_compiler = pytest.mark.skipif(
    not any(shutil.which(c) for c in ("g++", "c++", "clang++")), reason="inductor compiles C++ and needs a compiler"
)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm())


def _graphs() -> int:
    from torch._dynamo.utils import counters

    return int(counters["stats"]["unique_graphs"])


@pytest.mark.integration
@needs_compiler
@pytest.mark.parametrize(
    "name",
    [
        pytest.param("timm:resnet18", id="resnet18"),  # 20 BN layers: the same code, a quarter of the compile
        pytest.param("rrl", id="rrl", marks=pytest.mark.integration),  # the paper's ResNet-50, 53 layers
    ],
)
def test_ema_bn_runs_exactly_on_inductor(name) -> None:
    """fp32 features and statistics equal the torch EMA path after batches of two sizes (1e-5),
    under no_grad and inference_mode alike with one compiled graph per batch size; paused batches
    leave the statistics alone; reverting to frozen BatchNorm recompiles with constants."""
    ref = load_encoder(name, weights=None)
    randomise_bn(ref)
    fast = load_encoder(name, weights=None)
    fast.load_state_dict(ref.state_dict())
    convert_to_ema_bn(ref, 0.1)
    accelerate(fast, "inductor")
    convert_to_ema_bn(fast, 0.1)  # the backend takes its copy again: EMA layers now functional
    layers = len(ema_bn_layers(ref))
    assert fast.backend_info() == {"backend": "inductor", "precision": "fp32", "reason": "requested",
                                   "ema_bn_layers": layers}  # fmt: skip
    size = ref.input_size
    g = torch.Generator().manual_seed(1)
    graphs = _graphs()
    for n, mode in ((3, torch.no_grad), (2, torch.inference_mode), (3, torch.inference_mode), (2, torch.no_grad)):
        x = torch.rand(n, 3, size, size, generator=g)
        with mode():
            assert _rel(fast(x), ref(x)) < 1e-5
    assert _graphs() - graphs == 2  # one per batch size, whatever the caller's grad mode
    for a, b in zip(ema_bn_layers(ref), ema_bn_layers(fast), strict=True):
        assert _rel(b.running_mean, a.running_mean) < 1e-5 and _rel(b.running_var, a.running_var) < 1e-5
        assert int(b.num_batches_tracked) == int(a.num_batches_tracked) == 4
    moved = ema_bn_layers(fast)[-1].running_var.clone()
    with ema_bn_paused(ref), ema_bn_paused(fast), torch.no_grad():  # m = 0 fed: normalise, no update
        y = fast(x)
        assert _rel(y, ref(x)) < 1e-5
    assert torch.equal(ema_bn_layers(fast)[-1].running_var, moved)
    y.add_(1)  # a plain tensor outside inference mode, as torch's own output is
    revert_ema_bn(fast)
    revert_ema_bn(ref)
    assert fast.backend_info()["ema_bn_layers"] == 0
    frozen = fast.trunk.bn1.running_var.clone()
    with torch.no_grad():
        assert _rel(fast(x), ref(x)) < 1e-5
    assert torch.equal(fast.trunk.bn1.running_var, frozen)


def test_inductor_without_a_compiler_says_how_to_fix_it(monkeypatch) -> None:
    from hindex_repr import inductor

    monkeypatch.setattr(inductor.shutil, "which", lambda _name: None)
    with pytest.raises(ConfigError, match=r"no C\+\+ compiler .*\(apt-get install g\+\+\) or use backend='openvino'"):
        load_encoder("rrl", weights=None, backend="inductor")
    assert "for the CPU or CUDA, not mps; use backend='torch'" in inductor.inductor_unavailable("mps")
