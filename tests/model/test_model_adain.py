import pytest
import torch

from msxfer.model import adain, style_feature, style_stats


@pytest.fixture
def latents():
    gen = torch.Generator().manual_seed(0)
    z_c = torch.randn(2, 8, 40, generator=gen) * 2 + 1
    z_s = torch.randn(2, 8, 56, generator=gen) * torch.linspace(0.2, 3, 8)[:, None] - 2
    return z_c, z_s


def test_output_has_the_style_statistics(latents):
    z_c, z_s = latents
    mean_s, std_s = style_stats(z_s)
    mean, std = style_stats(adain(z_c, mean_s, std_s))
    assert (mean - mean_s).abs().max() < 1e-4 and (std - std_s).abs().max() < 1e-4


def test_strength_zero_half_and_own_style(latents):
    z_c, z_s = latents
    stats = style_stats(z_s)
    assert torch.equal(adain(z_c, *stats, strength=0.0), z_c)
    full = adain(z_c, *stats)
    assert torch.allclose(adain(z_c, *stats, strength=0.5), (full + z_c) / 2, atol=1e-6)
    assert (adain(z_c, *style_stats(z_c)) - z_c).abs().max() < 1e-5
    per_clip = adain(z_c, *stats, strength=torch.tensor([0.0, 1.0]))
    assert torch.equal(per_clip[0], z_c[0]) and torch.allclose(per_clip[1], full[1])


def test_channel_mask(latents):
    z_c, z_s = latents
    stats = style_stats(z_s)
    mask = torch.tensor([True, False] * 4)
    out = adain(z_c, *stats, channels=mask)
    assert torch.equal(out[:, ~mask], z_c[:, ~mask])
    assert torch.equal(out[:, mask], adain(z_c, *stats)[:, mask])
    with pytest.raises(ValueError, match="bool mask"):
        adain(z_c, *stats, channels=torch.ones(8))


def test_style_bank_vectors_and_bad_shapes(latents):
    z_c, z_s = latents
    mean_s, std_s = style_stats(z_s[:1])
    bank = adain(z_c, mean_s.reshape(8), std_s.reshape(8))  # (C',) vectors from a style bank
    assert torch.allclose(bank, adain(z_c, mean_s, std_s))
    with pytest.raises(ValueError, match="do not fit"):
        adain(z_c, mean_s.reshape(1, 8), std_s)


def test_style_feature(latents):
    z_c, _ = latents
    f = style_feature(z_c)
    mean, std = style_stats(z_c)
    assert f.shape == (2, 16)
    assert torch.equal(f[:, :8], mean[..., 0]) and torch.equal(f[:, 8:], std[..., 0])


def test_stats_are_population_stats_and_finite_on_one_frame():
    z = torch.tensor([[[1.0, 3.0]]])  # (1, 1, 2): mean 2, population std 1
    mean, std = style_stats(z, eps=0.0)
    assert mean.item() == 2.0 and std.item() == 1.0
    mean, std = style_stats(torch.randn(1, 4, 1))
    assert torch.isfinite(std).all()
    assert torch.isfinite(adain(torch.randn(1, 4, 1), mean, std)).all()
