"""Adaptive instance normalisation of flow latents, between the two passes.

Statistics are per channel over time. Variance is the population variance
(divide by T), so ``adain(z, *style_stats(s))`` has exactly the style's
statistics up to ``eps`` and a one-frame clip gives no NaN.

Reference: Huang & Belongie 2017, "Arbitrary style transfer in real-time
with adaptive instance normalization".
"""

from __future__ import annotations

import torch
from torch import Tensor


def style_stats(z: Tensor, eps: float = 1e-5) -> tuple[Tensor, Tensor]:
    """Per-channel mean and std over time of z (B, C', T') -> ((B, C', 1), (B, C', 1))."""
    mean = z.mean(dim=-1, keepdim=True)
    std = (z.var(dim=-1, keepdim=True, unbiased=False) + eps).sqrt()
    return mean, std


def style_feature(z: Tensor, eps: float = 1e-5) -> Tensor:
    """Style vector f = concat(mean, std) of z (B, C', T') -> (B, 2C') (paper eq. 6)."""
    mean, std = style_stats(z, eps)
    return torch.cat([mean, std], dim=1).squeeze(-1)


def adain(
    z_c: Tensor,
    mean_s: Tensor,
    std_s: Tensor,
    strength: float | Tensor = 1.0,
    channels: Tensor | None = None,
    eps: float = 1e-5,
) -> Tensor:
    """``alpha * (std_s * (z_c - mu_c) / sigma_c + mu_s) + (1 - alpha) * z_c``.

    z_c: (B, C', T') content latent; its stats are taken over its whole time axis.
    mean_s, std_s: (B, C', 1), (1, C', 1) or (C',) style statistics, e.g. from
        ``style_stats`` or a style bank.
    strength: alpha; 0 returns z_c exactly, 1 full AdaIN. A (B,) tensor gives one
        alpha per clip. Values outside [0, 1] extrapolate.
    channels: optional bool mask (C',); only True channels are restyled, the others
        are returned unchanged (a latent split where only some channels carry style).
    Returns (B, C', T').
    """
    mean_s, std_s = _as_stats(mean_s, z_c), _as_stats(std_s, z_c)
    mean_c, std_c = style_stats(z_c, eps)
    styled = std_s * (z_c - mean_c) / std_c + mean_s
    alpha = _as_strength(strength, z_c)
    # alpha * a + (1 - alpha) * z with alpha = 0 is z bit for bit (z + 0 * a).
    out = alpha * styled + (1 - alpha) * z_c
    if channels is None:
        return out
    if channels.dtype != torch.bool or channels.shape != (z_c.shape[1],):
        raise ValueError(
            f"channels must be a bool mask of shape ({z_c.shape[1]},), "
            f"got {channels.dtype} {tuple(channels.shape)}"
        )
    return torch.where(channels.to(z_c.device)[None, :, None], out, z_c)


def _as_stats(s: Tensor, z: Tensor) -> Tensor:
    """(C',) or (B, C', 1) statistics -> broadcastable to z (B, C', T')."""
    if s.dim() == 1:
        s = s[None, :, None]
    if s.dim() != 3 or s.shape[1] != z.shape[1] or s.shape[2] != 1:
        raise ValueError(
            f"style statistics of shape {tuple(s.shape)} do not fit a latent of shape "
            f"{tuple(z.shape)}; expected (B, {z.shape[1]}, 1) or ({z.shape[1]},)"
        )
    return s.to(z.dtype)


def _as_strength(strength: float | Tensor, z: Tensor) -> float | Tensor:
    """A float, or a (B,) tensor reshaped to (B, 1, 1)."""
    if isinstance(strength, Tensor):
        return strength.to(z.dtype).reshape(-1, 1, 1)
    return float(strength)
