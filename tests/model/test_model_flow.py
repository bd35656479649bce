import pytest
import torch
from torch.autograd.functional import jacobian

from msxfer.model import MPFN, FlowConfig
from msxfer.model.coupling import LocalSelfAttention

TEMPORALS = ["interpolate", "squeeze", "none"]
COUPLINGS = ["transformer", "conv"]


@pytest.mark.parametrize("dtype, atol", [(torch.float32, 1e-4), (torch.float64, 1e-10)])
@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("temporal", TEMPORALS)
def test_round_trip(temporal, coupling, dtype, atol, assert_invertible, trained_like):
    torch.manual_seed(0)
    cfg = FlowConfig(channels=124, cond_channels=4, coupling=coupling, temporal=temporal)
    x, r = torch.randn(2, 124, 32, dtype=dtype), torch.randn(2, 4, 32, dtype=dtype)
    model = trained_like(cfg, x, r, dtype)
    z = assert_invertible(model, x, r, atol)
    assert z.shape == (2, cfg.flow_channels, model.temporal.flow_frames(32))
    # Not trivially the identity: the couplings move the latent a long way.
    with torch.no_grad():
        linear_only = model.temporal.to_flow(x)
        for step in model.steps:
            linear_only = step.invconv(step.actnorm(linear_only))
    assert (z - linear_only).abs().max() > 0.5


def test_inverse_projects_onto_doubled_sequences(small_cfg, trained_like):
    torch.manual_seed(0)
    x, r = torch.randn(1, 6, 10, dtype=torch.float64), torch.randn(1, 2, 10, dtype=torch.float64)
    model = trained_like(small_cfg(), x, r, torch.float64)
    x2 = torch.randn(1, 6, 20, dtype=torch.float64)  # not a doubled sequence
    p = model.project(x2)
    assert torch.equal(p[..., 0::2], p[..., 1::2])
    assert torch.equal(model.project(p), p)
    assert torch.allclose(p[..., 0::2], (x2[..., 0::2] + x2[..., 1::2]) / 2)
    with torch.no_grad():  # decoding any latent gives the pair means of the flow-resolution output
        z = torch.randn(1, 6, 20, dtype=torch.float64)
        flow_out = z
        for step in reversed(model.steps):
            flow_out = step.inverse(flow_out, model.temporal.to_flow(r))
        assert torch.allclose(model.inverse(z, r), model.project(flow_out)[..., 0::2])


@pytest.mark.parametrize("temporal", ["interpolate", "none"])
def test_jacobian(temporal, trained_like):
    """Autograd Jacobian of the tiny flow matches finite differences and inverts."""
    torch.manual_seed(0)
    cfg = FlowConfig(channels=4, cond_channels=1, steps=2, width=8, heads=2, ff=8, band=4,
                     temporal=temporal)
    x, r = torch.randn(1, 4, 4, dtype=torch.float64), torch.randn(1, 1, 4, dtype=torch.float64)
    model = trained_like(cfg, x * 2, r, torch.float64)
    j = jacobian(lambda v: model(v, r), x).reshape(-1, x.numel())  # (C'T', CT)
    h, numeric = 1e-6, torch.empty_like(j)
    for k in range(x.numel()):
        e = torch.zeros(x.numel(), dtype=x.dtype)
        e[k] = h
        e = e.reshape(x.shape)
        with torch.no_grad():
            numeric[:, k] = ((model(x + e, r) - model(x - e, r)) / (2 * h)).reshape(-1)
    assert (j - numeric).abs().max() < 1e-7
    z = model(x, r).detach()
    j_inv = jacobian(lambda v: model.inverse(v, r), z).reshape(x.numel(), -1)  # (CT, C'T')
    assert (j_inv @ j - torch.eye(x.numel(), dtype=x.dtype)).abs().max() < 1e-10


@pytest.mark.parametrize("chunk", [7, 13])
@pytest.mark.parametrize("coupling", COUPLINGS)
@pytest.mark.parametrize("temporal", TEMPORALS)
def test_chunked_equals_one_pass(temporal, coupling, chunk, small_cfg, trained_like):
    torch.manual_seed(0)
    cfg = small_cfg(temporal=temporal, coupling=coupling, layers=1 if coupling != "conv" else 3)
    frames = 62  # several receptive fields long, divisible by neither chunk
    x = torch.randn(1, 6, frames, dtype=torch.float64)
    r = torch.randn(1, 2, frames, dtype=torch.float64)
    model = trained_like(cfg, x, r, torch.float64)
    with torch.no_grad():
        z = model(x, r)
        zc = model.encode_chunked(x, r, chunk)
        assert zc.shape == z.shape and (zc - z).abs().max() < 1e-10
        z_other = z + 0.3 * torch.randn_like(z)  # decode a latent that is not an encoding
        xd, xdc = model.inverse(z_other, r), model.decode_chunked(z_other, r, chunk)
        assert xdc.shape == xd.shape and (xdc - xd).abs().max() < 1e-10


def test_chunked_float32_and_bounded_attention(small_cfg, trained_like, monkeypatch):
    torch.manual_seed(0)
    frames, chunk = 300, 16
    x, r = torch.randn(1, 6, frames), torch.randn(1, 2, frames)
    model = trained_like(small_cfg(), x, r)
    seen = []
    original = LocalSelfAttention.forward
    def spy(self, h, lengths=None):
        seen.append(h.shape[1])  # (B, T', W): frames one attention call sees
        return original(self, h, lengths)

    monkeypatch.setattr(LocalSelfAttention, "forward", spy)
    with torch.no_grad():
        zc = model.encode_chunked(x, r, chunk)
        assert max(seen) <= 2 * (chunk + 2 * model.temporal.model_margin(model.receptive_field()))
        assert (zc - model(x, r)).abs().max() < 1e-5
        assert (model.decode_chunked(zc, r, chunk) - x).abs().max() < 1e-4


def test_shape_errors_are_clear(small_cfg):
    model = MPFN(small_cfg(temporal="squeeze"))
    with pytest.raises(ValueError, match="even number of frames.*T=33"):
        model(torch.randn(1, 6, 33), torch.randn(1, 2, 33))
    with pytest.raises(ValueError, match=r"r has shape \(1, 2, 30\)"):
        model(torch.randn(1, 6, 32), torch.randn(1, 2, 30))
    with pytest.raises(ValueError, match=r"expected \(B, 6, 32\)"):
        model(torch.randn(1, 5, 32), torch.randn(1, 2, 32))
    with pytest.raises(ValueError, match="needs a condition"):
        model(torch.randn(1, 6, 32))
    with pytest.raises(ValueError, match="chunk=0"):
        model.encode_chunked(torch.randn(1, 6, 32), torch.randn(1, 2, 32), 0)


def test_unconditioned_flow(small_cfg, assert_invertible, trained_like):
    torch.manual_seed(0)
    x = torch.randn(2, 6, 16, dtype=torch.float64)
    model = trained_like(small_cfg(cond_channels=0), x, None, torch.float64)
    assert_invertible(model, x, None, 1e-10)


@pytest.mark.parametrize("coupling", COUPLINGS)
def test_every_parameter_gets_a_gradient(coupling, small_cfg, trained_like):
    torch.manual_seed(0)
    x, r = torch.randn(2, 6, 12), torch.randn(2, 2, 12)
    model = trained_like(small_cfg(coupling=coupling, layers=2), x, r).train()
    z = model(x, r)
    loss = z.pow(2).mean() + model.inverse(z.flip(-1), r).pow(2).mean()
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().max() == 0]
    assert not missing, missing


@pytest.mark.parametrize("coupling", ["transformer", "conv"])
def test_batched_passes_equal_one_clip_at_a_time(small_cfg, trained_like, coupling):
    """encode_batch / decode_batch: a clip's result does not depend on its batch (to the bit), it
    matches the unpadded pass to float rounding, and long clips take the chunked path."""
    torch.manual_seed(1)
    lengths, chunk = [5, 16, 17, 31, 40, 3, 70], 48
    xs, rs = [torch.randn(6, n) for n in lengths], [torch.randn(2, n) for n in lengths]
    model = trained_like(small_cfg(coupling=coupling), torch.randn(2, 6, 40), torch.randn(2, 2, 40))
    with torch.no_grad():
        zs = model.encode_batch(xs, rs, chunk)
        alone = [model.encode_batch([x], [r], chunk)[0] for x, r in zip(xs, rs)]
        assert all(torch.equal(a, b) for a, b in zip(zs, alone))
        for x, r, z in zip(xs, rs, zs):
            assert z.shape == model(x[None], r[None]).shape[1:]
            assert (z - model.encode_chunked(x[None], r[None], chunk)[0]).abs().max() < 1e-4
        back = model.decode_batch(zs, rs, chunk)
        assert all(torch.equal(a, model.decode_batch([z], [r], chunk)[0]) for a, z, r in zip(back, zs, rs))
        assert max((a - x).abs().max().item() for a, x in zip(back, xs)) < 1e-4
