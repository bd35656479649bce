"""Shared helpers for the model tests, exposed as fixtures (no import path tricks)."""

from __future__ import annotations

from typing import Callable

import pytest
import torch
from torch import Tensor, nn

from msxfer.model import MPFN, FlowConfig
from msxfer.model.coupling import AdditiveCoupling


def _assert_invertible(model: MPFN, x: Tensor, r: Tensor | None, atol: float) -> Tensor:
    """inverse(forward(x)) == x to ``atol`` (max abs error); returns z."""
    with torch.no_grad():
        z = model(x, r)
        back = model.inverse(z, r)
    assert back.shape == x.shape and back.dtype == x.dtype
    err = (back - x).abs().max().item()
    assert err < atol, f"round-trip error {err:.3g} >= {atol:.3g}"
    return z


def _randomise_outputs(model: nn.Module, std: float = 0.05, seed: int = 1) -> None:
    """Give every coupling's zero-initialised output layer random weights (as after training)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, AdditiveCoupling):
                for p in module.net.out.parameters():
                    p.copy_(torch.randn(p.shape, generator=gen, dtype=p.dtype) * std)


def _trained_like(cfg: FlowConfig, x: Tensor, r: Tensor | None, dtype=torch.float32) -> MPFN:
    """A flow with random coupling outputs and ActNorm initialised on (x, r), in eval mode."""
    model = MPFN(cfg).to(dtype)
    _randomise_outputs(model)
    model.initialise(x.to(dtype), None if r is None else r.to(dtype))
    return model.eval()


@pytest.fixture
def assert_invertible() -> Callable[..., Tensor]:
    return _assert_invertible


@pytest.fixture
def randomise_outputs() -> Callable[..., None]:
    return _randomise_outputs


@pytest.fixture
def trained_like() -> Callable[..., MPFN]:
    return _trained_like


@pytest.fixture
def small_cfg() -> Callable[..., FlowConfig]:
    """A tiny, fast flow: RF = steps * layers * band // 2 = 8 flow frames for the transformer."""

    def make(**kw) -> FlowConfig:
        base = dict(channels=6, cond_channels=2, steps=2, width=16, heads=2, ff=16, band=8)
        base.update(kw)
        return FlowConfig(**base)

    return make
