import torch

from msxfer.model import MPFN, FlowConfig
from msxfer.model.layers import ActNorm, InvConv1x1


def _skewed_batch(b=4, c=6, t=32, seed=0):
    """Channels with different means and scales, as unnormalised features would have."""
    gen = torch.Generator().manual_seed(seed)
    scale = torch.linspace(0.5, 5.0, c)[None, :, None]
    shift = torch.linspace(-3.0, 3.0, c)[None, :, None]
    return torch.randn(b, c, t, generator=gen) * scale + shift


def _channel_stats(y):
    return y.mean(dim=(0, 2)), y.var(dim=(0, 2), unbiased=False).sqrt()


def test_actnorm_init_normalises_the_init_batch():
    x = _skewed_batch()
    norm = ActNorm(6).train()
    mean, std = _channel_stats(norm(x))
    assert bool(norm.initialised)
    assert mean.abs().max() < 1e-5 and (std - 1).abs().max() < 1e-5
    assert torch.allclose(norm.inverse(norm(x)), x, atol=1e-5)


def test_actnorm_floors_the_std_of_still_channels():
    x = _skewed_batch()
    x[:, 2] = 5.0  # never moves
    x[:, 3] = 1.0 + 1e-6 * torch.randn(4, 32)  # numerically still
    norm = ActNorm(6, min_std=0.1).train()
    y = norm(x)
    assert norm.log_scale.exp().max() <= 10.0 + 1e-4
    assert y[:, 2].abs().max() < 1e-5
    assert y[:, 3].abs().max() < 1e-4  # amplified 10x at most, not to unit std
    assert torch.isfinite(y).all()


def test_actnorm_does_not_init_in_eval_or_twice():
    x = _skewed_batch()
    norm = ActNorm(6).eval()
    assert torch.equal(norm(x), x) and not bool(norm.initialised)
    norm.train()
    norm(x)
    bias = norm.bias.detach().clone()
    norm(x * 3 + 1)
    assert torch.equal(norm.bias, bias)


def test_actnorm_flag_survives_state_dict():
    x = _skewed_batch()
    a = ActNorm(6).train()
    a(x)
    assert "initialised" in a.state_dict()
    b = ActNorm(6).train()
    b.load_state_dict(a.state_dict())
    assert torch.equal(b(x * 2 - 1), a(x * 2 - 1))


def test_model_initialise_is_sequential_and_reload_never_reinits(randomise_outputs):
    torch.manual_seed(0)
    cfg = FlowConfig(channels=6, cond_channels=2, steps=3, width=16, ff=16, band=8)
    x, r = _skewed_batch(), torch.randn(4, 2, 32)
    model = MPFN(cfg)
    randomise_outputs(model, std=0.5)  # so each step's input has its own statistics
    model.initialise(x, r)
    outputs = []
    hook = lambda module, inputs, out: outputs.append(out)  # noqa: E731
    hooks = [s.actnorm.register_forward_hook(hook) for s in model.steps]
    model.eval()(x, r)
    for h in hooks:
        h.remove()
    for y in outputs:  # every ActNorm normalises its own input, not x
        mean, std = _channel_stats(y)
        assert mean.abs().max() < 1e-4 and (std - 1).abs().max() < 1e-4
    assert all(bool(s.actnorm.initialised) for s in model.steps)
    assert "steps.0.actnorm.initialised" in model.state_dict()

    torch.manual_seed(1)
    fresh = MPFN(cfg)
    fresh.load_state_dict(model.state_dict())
    other = torch.randn(2, 6, 16) * 7  # would give other stats if it re-initialised
    rr = torch.randn(2, 2, 16)
    assert torch.equal(fresh.train()(other, rr), model.train()(other, rr))


def test_invconv_round_trip_and_orthogonal_init():
    torch.manual_seed(0)
    conv = InvConv1x1(124).double()
    w = conv.weight()
    assert torch.allclose(w @ w.T, torch.eye(124, dtype=w.dtype), atol=1e-6)
    x = torch.randn(3, 124, 20, dtype=torch.float64) * 3
    with torch.no_grad():
        assert (conv.inverse(conv(x)) - x).abs().max() < 1e-12
        assert (conv(conv.inverse(x)) - x).abs().max() < 1e-12


def test_invconv_is_repeatable_and_stays_triangular():
    torch.manual_seed(5)
    a = InvConv1x1(8)
    torch.manual_seed(5)
    b = InvConv1x1(8)
    assert torch.equal(a.weight(), b.weight())
    with torch.no_grad():  # entries outside the triangles must have no effect
        b.lower.add_(torch.triu(torch.ones(8, 8)))
        b.upper.add_(torch.tril(torch.ones(8, 8)))
    assert torch.equal(a.weight(), b.weight())
