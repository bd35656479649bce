"""The style-separation term of training: eq. 6 as written, and the batch's silhouette."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.metrics import silhouette_score

from msxfer.model.losses import LossWeights, _triplet, separation_loss


def _batch(seed: int = 0, b: int = 12, dim: int = 6, spread: float = 1.0):
    g = torch.Generator().manual_seed(seed)
    centres = 3.0 * torch.randn(4, dim, generator=g)
    s_a = torch.randint(0, 4, (b,), generator=g)
    s_n = (s_a + torch.randint(1, 4, (b,), generator=g)) % 4
    f = lambda s: centres[s] + spread * torch.randn(b, dim, generator=g)  # noqa: E731
    return f(s_a), f(s_a), f(s_n), s_a, s_n


def test_paper_form_is_eq6_and_is_met_by_scaling_the_latent():
    f_a, f_p, f_n, s_a, s_n = _batch()
    w = LossWeights(separation="paper")
    assert torch.equal(separation_loss(f_a, f_p, f_n, s_a, s_n, w), _triplet(f_a, f_p, f_n, w.margin))
    # an absolute margin: scaling the vectors up drives the hinge to zero without moving any cluster
    assert float(separation_loss(100 * f_a, 100 * f_p, 100 * f_n, s_a, s_n, w)) == 0.0


def test_the_silhouette_form_does_not_change_when_the_latent_is_scaled():
    f_a, f_p, f_n, s_a, s_n = _batch()
    w = LossWeights(separation="silhouette")
    base = separation_loss(f_a, f_p, f_n, s_a, s_n, w)
    scaled = separation_loss(100 * f_a, 100 * f_p, 100 * f_n, s_a, s_n, w)
    assert float(base) > 0 and torch.allclose(base, scaled, rtol=1e-4)


def test_silhouette_form_is_one_minus_the_silhouette_coefficient():
    f_a, f_p, f_n, s_a, s_n = _batch(seed=3, b=16)
    f = torch.cat([f_a, f_p, f_n]).double()
    labels = torch.cat([s_a, s_a, s_n])
    counts = torch.bincount(labels)
    assert (counts[labels] > 1).all(), "every point needs a partner for sklearn's value to be comparable"
    loss = separation_loss(f_a.double(), f_p.double(), f_n.double(), s_a, s_n, LossWeights(separation="silhouette"))
    expected = 1.0 - silhouette_score(f.numpy(), labels.numpy())
    assert abs(float(loss) - expected) < 1e-6


def test_the_silhouette_form_falls_as_clusters_tighten_and_stops_at_its_target():
    w = LossWeights(separation="silhouette")
    loose = separation_loss(*_batch(spread=3.0), w)
    tight = separation_loss(*_batch(spread=0.05), w)
    assert float(tight) < float(loose)
    # with a target, points whose silhouette reaches it no longer count: tight clusters give 0
    capped = LossWeights(separation="silhouette", silhouette_target=0.6)
    assert float(separation_loss(*_batch(spread=0.05), capped)) == 0.0
    assert 0.0 < float(separation_loss(*_batch(spread=3.0), capped)) < float(loose)


@pytest.mark.parametrize("form", ["silhouette"])
def test_the_silhouette_form_has_a_gradient(form):
    f_a, f_p, f_n, s_a, s_n = (t.requires_grad_() if t.is_floating_point() else t for t in _batch(spread=3.0))
    f_a[0].data.copy_(f_p[0].data)  # a window drawn twice: zero distance must not give NaN
    separation_loss(f_a, f_p, f_n, s_a, s_n, LossWeights(separation=form)).backward()
    for t in (f_a, f_p, f_n):
        assert torch.isfinite(t.grad).all() and float(t.grad.abs().sum()) > 0


def test_unknown_form_and_missing_labels_are_refused():
    f_a, f_p, f_n, s_a, s_n = _batch()
    with pytest.raises(ValueError, match="expected one of"):
        separation_loss(f_a, f_p, f_n, s_a, s_n, LossWeights(separation="cosine"))
    with pytest.raises(ValueError, match="style labels"):
        separation_loss(f_a, f_p, f_n, None, None, LossWeights(separation="silhouette"))
    assert np.isfinite(float(separation_loss(f_a, f_p, f_n, None, None, LossWeights())))
