import pytest
import torch

from msxfer.model import MPFN, FlowConfig
from msxfer.model.coupling import AdditiveCoupling

COUPLINGS = ["transformer", "conv"]


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_coupling_is_identity_at_init(coupling):
    torch.manual_seed(0)
    cfg = FlowConfig(channels=124, cond_channels=4, coupling=coupling)
    layer = AdditiveCoupling(cfg)
    x, r = torch.randn(2, 124, 64), torch.randn(2, 4, 64)
    assert torch.equal(layer(x, r), x)
    assert torch.equal(layer.inverse(x, r), x)


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_coupling_uses_the_condition(coupling, randomise_outputs):
    torch.manual_seed(0)
    layer = AdditiveCoupling(FlowConfig(channels=8, cond_channels=2, coupling=coupling))
    randomise_outputs(layer)
    x, r = torch.randn(1, 8, 16), torch.randn(1, 2, 16)
    with torch.no_grad():
        y = layer(x, r)
        assert torch.equal(y[:, :4], x[:, :4])  # z1 passes unchanged
        assert not torch.allclose(y, layer(x, r + 1))


@pytest.mark.parametrize(
    "kw, expected",
    [
        (dict(steps=2, layers=1, band=8), 8),
        (dict(steps=2, layers=2, band=9), 16),
        (dict(steps=3, layers=0, band=8), 0),
        (dict(steps=2, layers=3, coupling="conv"), 6),
        (dict(steps=4, layers=0, coupling="conv"), 0),
    ],
)
def test_receptive_field(kw, expected):
    assert MPFN(FlowConfig(channels=4, cond_channels=1, **kw)).receptive_field() == expected


@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("temporal", ["interpolate", "squeeze", "none"])
def test_encoder_is_local(coupling, temporal, small_cfg, trained_like):
    """Perturbing model frame 0 changes flow frames up to exactly the receptive field."""
    torch.manual_seed(0)
    cfg = small_cfg(coupling=coupling, temporal=temporal, layers=2 if coupling == "conv" else 1)
    x, r = torch.randn(1, 6, 48, dtype=torch.float64), torch.randn(1, 2, 48, dtype=torch.float64)
    model = trained_like(cfg, x, r, torch.float64)
    x2 = x.clone()
    x2[..., 0] += 1.0
    with torch.no_grad():
        diff = (model(x2, r) - model(x, r)).abs().amax(dim=(0, 1))  # (T',)
    first_flow_frames = {"interpolate": 2, "squeeze": 1, "none": 1}[temporal]
    last = first_flow_frames - 1 + model.receptive_field()
    assert diff[last + 1 :].max() == 0.0
    assert diff[last] > 1e-9  # the receptive field is not an overestimate


def test_decoder_is_local(small_cfg, trained_like):
    torch.manual_seed(0)
    cfg = small_cfg()
    x, r = torch.randn(1, 6, 40, dtype=torch.float64), torch.randn(1, 2, 40, dtype=torch.float64)
    model = trained_like(cfg, x, r, torch.float64)
    with torch.no_grad():
        z = model(x, r)
        z2 = z.clone()
        z2[..., 0] += 1.0
        diff = (model.inverse(z2, r) - model.inverse(z, r)).abs().amax(dim=(0, 1))  # (T,)
    last = model.receptive_field() // 2  # flow frame RF lies in model frame RF // 2
    assert diff[last + 1 :].max() == 0.0 and diff[last] > 1e-9
