"""The style-separation terms: the relative-margin triplets cannot be met by scaling the latent."""
from __future__ import annotations

import torch

from msxfer.model.losses import LossWeights, separation_loss


def _batch(spread: float, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    centres = torch.randn(4, 6, generator=g) * 10
    s = torch.arange(4).repeat_interleave(3)  # 12 anchors, 4 styles
    f = centres[s] + spread * torch.randn(12, 6, generator=g)
    return f, s


def test_ratio_separation_is_zero_for_apart_styles_and_blind_to_scale():
    w = LossWeights(separation="ratio")
    f, s = _batch(0.05)
    positives = f + 0.05 * torch.randn(12, 6, generator=torch.Generator().manual_seed(2))  # the anchors' styles
    assert separation_loss(f, positives, f.flip(0), s, s.flip(0), w) == 0  # every other style far off
    mixed, s2 = _batch(20.0)
    loss = separation_loss(mixed, mixed, mixed.flip(0), s2, s2.flip(0), w)
    assert loss > 0.1
    scaled = separation_loss(100 * mixed, 100 * mixed, 100 * mixed.flip(0), s2, s2.flip(0), w)
    torch.testing.assert_close(scaled, loss)  # scaling the latent cannot meet it
    paper = LossWeights(separation="paper")
    assert separation_loss(100 * mixed, 100 * mixed.roll(1, 0), 100 * mixed.flip(0), None, None, paper) != \
        separation_loss(mixed, mixed.roll(1, 0), mixed.flip(0), None, None, paper)  # eq. 6 is not


def test_soft_ratio_separation_keeps_pulling_where_the_hinge_is_met():
    f, s = _batch(0.05)
    positives = f + 0.05 * torch.randn(12, 6, generator=torch.Generator().manual_seed(2))
    hinge = separation_loss(f, positives, f.flip(0), s, s.flip(0), LossWeights(separation="ratio"))
    soft = separation_loss(f, positives, f.flip(0), s, s.flip(0), LossWeights(separation="soft-ratio"))
    assert hinge == 0 and 0 < soft < 0.1  # met, yet still a gradient
    mixed, s2 = _batch(20.0)
    far = separation_loss(mixed, mixed, mixed.flip(0), s2, s2.flip(0), LossWeights(separation="soft-ratio"))
    assert far > 10 * soft
