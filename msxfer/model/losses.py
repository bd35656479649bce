"""Training losses of M-PFN (paper eq. 4-9), with the decoded output projected before re-encoding.

Reference: Gao et al., "Motion-oriented projection flow network for unpaired motion style
transfer" (the M-PFN paper), section 3.3; Huang & Belongie 2017 (AdaIN content/style losses);
Aberman et al. 2020 (style triplet loss).

For an exactly invertible flow G, ``G(G^-1(p)) = p`` and ``G^-1(G(x)) = x``, so eq. 4, 5 and 7
are identically zero as written (DESIGN.md measured it). They carry signal once the decoded motion
is first projected back to a valid motion: undo the x2 doubling (the flow's inverse averages frame
pairs) and renormalise every joint quaternion, then encode again. That is what ``project_valid``
does and what every term below re-encodes.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import Tensor

from .adain import adain, style_feature, style_stats
from .critic import critic_losses
from ..style_offsets import shifted_stats


@dataclass
class LossWeights:
    """Weights of eq. 9 (paper defaults) and the triplet margin delta of eq. 6."""

    content: float = 3.0
    style: float = 3.0
    triplet: float = 0.1
    recon: float = 4.0
    quat: float = 1.0
    margin: float = 5.0
    # eq. 6 as written ("paper": one triplet per anchor, absolute margin), or the silhouette of the
    # batch's style vectors ("silhouette"), which scaling the latent cannot change; each point's
    # silhouette counts up to silhouette_target (1: all the way)
    separation: str = "paper"
    silhouette_target: float = 1.0
    critic_style: float = 0.0  # output judged by the frozen critic: reads as the target style
    critic_content: float = 0.0  # ... and still as the content's kind of motion
    keep: float = 0.0  # L1 between decoded output and content features (stay the same motion)
    # the decoded output's own statistics in motion space (``motion_stats``: pose and velocity, per
    # feature channel) against the content's moved by style offsets fitted on the input features
    motion: float = 0.0
    # the decoded output's log energy per channel in frequency bands of the window (``band_energy``:
    # rhythm, bounce, jerkiness) against the content's moved by style offsets fitted the same way
    rhythm: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def quaternions(x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Normalised features ``x (B, 4J, T)`` -> raw quaternions ``(B, J, 4, T)``."""
    raw = x * std[:, None] + mean[:, None]
    return raw.reshape(x.shape[0], -1, 4, x.shape[-1])


def project_valid(x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Renormalise the joint quaternions of normalised features ``x (B, 4J, T)``."""
    q = quaternions(x, mean, std)
    q = q / q.norm(dim=2, keepdim=True).clamp_min(1e-6)
    return (q.reshape(x.shape) - mean[:, None]) / std[:, None]


def mpfn_losses(model, batch: dict[str, Tensor], mean: Tensor, std: Tensor, w: LossWeights,
                critic=None, mask: Tensor | None = None) -> dict[str, Tensor]:
    """All loss terms and their weighted total.

    batch: ``x``, ``r`` (anchor content clips, (B, C, T), (B, 4, T)); ``x_pos``, ``r_pos`` (another
    clip of the anchor's style); ``x_sty``, ``r_sty`` (a clip of another style: the style input of
    the transfer and the triplet's negative); with a critic also ``style_sty`` (B,) and ``content`` (B,);
    optionally ``strength`` (B,): each transfer's AdaIN strength (1 where absent), the style term
    then aims at the blended statistics and the critic's style term is weighted by it;
    optionally ``delta`` (B, 2C'): the AdaIN target is then the content's own statistics shifted by
    the style offsets ``O[style_sty, content] - O[style, content]`` (``msxfer.style_offsets``), not the
    style clip's.
    ``mask`` (C',) bool: the latent channels that carry style (AdaIN and the triplet act on them
    only); None for all.
    """
    z_c = model(batch["x"], batch["r"])
    z_p = model(batch["x_pos"], batch["r_pos"])
    z_s = model(batch["x_sty"], batch["r_sty"])
    if "delta" in batch:  # style offsets: the content's own statistics with only their style part moved
        mu_s, sd_s = shifted_stats(*style_stats(z_c), batch["delta"])
    else:  # the paper: the style clip's statistics
        mu_s, sd_s = style_stats(z_s)
    a = batch.get("strength")
    p = adain(z_c, mu_s, sd_s, 1.0 if a is None else a, channels=mask)
    if a is not None:  # what a transfer at strength a aims at: the statistics blended (AdaIN is affine)
        mu_c, sd_c = style_stats(z_c)
        k = a.reshape(-1, 1, 1)
        mu_s, sd_s = k * mu_s + (1 - k) * mu_c, k * sd_s + (1 - k) * sd_c
    y_raw = model.inverse(p, batch["r"])
    z_y = model(project_valid(y_raw, mean, std), batch["r"])
    mu_y, sd_y = style_stats(z_y)
    terms = {
        "content": (z_y - p).pow(2).mean(dim=(1, 2)).sqrt().mean(),
        "style": _stat_gap(mu_y, sd_y, mu_s, sd_s),
        "triplet": separation_loss(*(style_feature(z if mask is None else z[:, mask]) for z in (z_c, z_p, z_s)),
                                   batch.get("style"), batch.get("style_sty"), w),
        "recon": _recon(model, z_c, batch, mean, std) if w.recon else z_c.new_zeros(()),
        "quat": _unit_quat(y_raw, mean, std),
    }
    total = (w.content * terms["content"] + w.style * terms["style"] + w.triplet * terms["triplet"]
             + w.recon * terms["recon"] + w.quat * terms["quat"])
    if critic is not None:
        y = project_valid(y_raw, mean, std)
        terms["critic_style"], terms["critic_content"] = critic_losses(critic, y, batch["style_sty"], batch["content"],
                                                                       style_weight=a)
        terms["keep"] = (y - batch["x"]).abs().mean()
        total = total + w.critic_style * terms["critic_style"] + w.critic_content * terms["critic_content"] \
            + w.keep * terms["keep"]
    if "delta_motion" in batch:
        terms["motion"] = motion_style_loss(project_valid(y_raw, mean, std), batch["x"], batch["delta_motion"], a)
        total = total + w.motion * terms["motion"]
    if "delta_rhythm" in batch:
        terms["rhythm"] = rhythm_loss(project_valid(y_raw, mean, std), batch["x"], batch["delta_rhythm"], a)
        total = total + w.rhythm * terms["rhythm"]
    terms["total"] = total
    return terms


def motion_stats(x: Tensor) -> tuple[tuple[Tensor, Tensor], tuple[Tensor, Tensor]]:
    """Motion-space statistics of normalised features ``x (B, C, T)``: per channel mean and std over
    time of the pose and of its frame-to-frame velocity, each ``((B, C, 1), (B, C, 1))``."""
    return style_stats(x), style_stats(x[..., 1:] - x[..., :-1])


def motion_stat_vector(x: Tensor) -> Tensor:
    """``(B, 4C)``: concat(pose mean, pose log std, velocity mean, velocity log std) of ``x (B, C, T)``,
    the vector the motion-space style offsets are fitted on (``style_offsets.fit_action_offsets``)."""
    (m, s), (mv, sv) = motion_stats(x)
    return torch.cat([m, s.log(), mv, sv.log()], dim=1)[..., 0]


def motion_style_loss(y: Tensor, x: Tensor, delta: Tensor, strength: Tensor | None = None) -> Tensor:
    """The decoded output ``y (B, C, T)``'s motion statistics against the content ``x``'s moved by
    ``delta (B, 4C)`` (``motion_stat_vector`` space), blended toward the content's at ``strength``:
    RMS over channels of the mean and std differences, pose and velocity, averaged over the batch."""
    n = x.shape[1]
    k = None if strength is None else strength.reshape(-1, 1, 1)
    loss = x.new_zeros(())
    for (mu_y, sd_y), (mu_c, sd_c), d in zip(motion_stats(y), motion_stats(x), (delta[:, :2 * n], delta[:, 2 * n:])):
        mu_t, sd_t = shifted_stats(mu_c, sd_c, d)
        if k is not None:
            mu_t, sd_t = k * mu_t + (1 - k) * mu_c, k * sd_t + (1 - k) * sd_c
        loss = loss + _stat_gap(mu_y, sd_y, mu_t, sd_t)
    return loss


# rfft bins of a window: at 30 fps and 32 frames 0.94 Hz apart, so about 1, 2, 3, 4-5, 5.6-7.5 and
# 8.4-15 Hz; bin 0 (the mean) is left out, so posture does not enter the rhythm
BANDS = ((1, 2), (2, 3), (3, 4), (4, 6), (6, 9), (9, 17))
BAND_FLOOR = 1e-3  # added to each band's mean energy before the log: channels that never move stay finite


def band_energy(x: Tensor) -> Tensor:
    """``(B, C * bands)``: log mean power of normalised features ``x (B, C, T)`` in each of ``BANDS``
    (bins past the window's own last one are left out), channel-major."""
    spec = torch.fft.rfft(x - x.mean(dim=-1, keepdim=True), dim=-1).abs().pow(2) / x.shape[-1]
    n = spec.shape[-1]
    bands = [spec[..., lo:min(hi, n)].mean(dim=-1) for lo, hi in BANDS if lo < n]
    return torch.stack(bands, dim=-1).add(BAND_FLOOR).log().flatten(1)


def rhythm_loss(y: Tensor, x: Tensor, delta: Tensor, strength: Tensor | None = None) -> Tensor:
    """RMS over channels and bands of the decoded output ``y (B, C, T)``'s ``band_energy`` against
    the content ``x``'s moved by ``delta (B, C * bands)`` (times ``strength``), averaged over the batch."""
    k = 1.0 if strength is None else strength.reshape(-1, 1)
    return (band_energy(y) - band_energy(x) - k * delta).pow(2).mean(dim=1).sqrt().mean()


def _stat_gap(mu: Tensor, sd: Tensor, mu_t: Tensor, sd_t: Tensor) -> Tensor:
    """RMS over channels of the mean and std differences ``(B, C, 1)`` to a target, summed, batch mean."""
    return ((mu - mu_t).pow(2).mean(dim=(1, 2)).sqrt() + (sd - sd_t).pow(2).mean(dim=(1, 2)).sqrt()).mean()


def _recon(model, z_c: Tensor, batch: dict[str, Tensor], mean: Tensor, std: Tensor) -> Tensor:
    """Eq. 7: the clip transferred onto itself, decoded and projected, against the input (L1)."""
    y = model.inverse(adain(z_c, *style_stats(z_c)), batch["r"])
    return (project_valid(y, mean, std) - batch["x"]).abs().mean()


SEPARATIONS = ("paper", "silhouette", "ratio", "soft-ratio")
RATIO = 3.0  # --separation ratio: another style's clip at least this many times farther than one's own


def separation_loss(f_a: Tensor, f_p: Tensor, f_n: Tensor, s_a: Tensor | None, s_n: Tensor | None,
                    w: LossWeights) -> Tensor:
    """The style-separation term: eq. 6 (``w.separation == "paper"``), or ``mean(relu(target -
    s_i))`` over the silhouettes ``s_i`` of all ``3B`` style vectors of the batch by style, which
    needs the style labels ``s_a`` (anchor and positive) and ``s_n`` (negative).

    Eq. 6's hinge has an absolute margin, which a flow meets by scaling its latent: measured on the
    unseen-style run, the term is 0 from step 500 on and gives no more gradient. The silhouette is a
    ratio of distances, so only the arrangement of the clusters counts.
    """
    if w.separation == "paper":
        return _triplet(f_a, f_p, f_n, w.margin)
    if w.separation not in SEPARATIONS:
        raise ValueError(f"separation {w.separation!r}: expected one of {', '.join(SEPARATIONS)}")
    if s_a is None or s_n is None:
        raise ValueError(f"separation {w.separation!r} needs the batch's style labels")
    f = torch.cat([f_a, f_p, f_n])
    s = torch.cat([s_a, s_a, s_n])
    d = (f[:, None] - f[None]).pow(2).sum(-1).add(1e-8).sqrt()  # (3B, 3B); eps: a window drawn twice
    eye = torch.eye(len(f), dtype=torch.bool, device=f.device)
    same = (s[:, None] == s[None]) & ~eye
    if w.separation in ("ratio", "soft-ratio"):
        return _ratio_triplets(d, same, (s[:, None] != s[None]), soft=w.separation == "soft-ratio")
    return torch.relu(w.silhouette_target - _soft_silhouette(d, s, same)).mean()


def _ratio_triplets(d: Tensor, same: Tensor, other: Tensor, soft: bool = False) -> Tensor:
    """Eq. 6 with a relative margin, over every triplet of the batch: ``relu(log d_ij - log d_ik +
    log RATIO)`` for each point ``i``, each ``j`` of its style and each ``k`` of another, averaged over
    the triplets that violate it. A ratio of distances, so scaling the latent cannot meet it; it is
    not the silhouette (no cluster means, no nearest other cluster), which stays a measure. ``soft``:
    ``softplus`` for the hinge, averaged over every triplet, which never stops pulling (the hinge
    was met within the batch from about step 1000 on)."""
    log_d = d.log()
    gap = log_d[:, :, None] - log_d[:, None, :] + float(np.log(RATIO))  # (i, j, k)
    valid = same[:, :, None] & other[:, None, :]
    if soft:
        return (torch.nn.functional.softplus(gap) * valid).sum() / valid.sum().clamp_min(1)
    viol = torch.relu(gap) * valid
    active = (viol > 0).sum().clamp_min(1)
    return viol.sum() / active


def _soft_silhouette(d: Tensor, s: Tensor, same: Tensor) -> Tensor:
    """Silhouette of each point that has a partner of its style: ``(b - a) / max(a, b)`` with ``a``
    the mean distance to its own style and ``b`` the least mean distance to another style."""
    styles = torch.unique(s)
    onehot = (s[:, None] == styles[None]).to(d.dtype)  # (N, S)
    per_style = (d @ onehot) / onehot.sum(0)  # (N, S) mean distance to each style (self included)
    own = s[:, None] == styles[None]
    a = (d * same).sum(1) / same.sum(1).clamp_min(1)
    b = per_style.masked_fill(own, float("inf")).min(1).values
    keep = same.any(1)
    return ((b - a) / torch.maximum(a, b))[keep]


def _triplet(f_a: Tensor, f_p: Tensor, f_n: Tensor, margin: float) -> Tensor:
    """Eq. 6 on whole style vectors ``f (B, 2C')``: distances between vectors, hinge at ``margin``."""
    d_ap = (f_a - f_p).norm(dim=1)
    d_an = (f_a - f_n).norm(dim=1)
    return torch.relu(d_ap - d_an + margin).mean()


def _unit_quat(x: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """Eq. 8: how far decoded quaternions are from unit length, averaged over frames."""
    q = quaternions(x, mean, std)
    return (q.norm(dim=2) - 1.0).pow(2).mean()
