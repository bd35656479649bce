"""Additive coupling and the nets it can use (local Transformer, conv stack).

``z2' = z2 + net(concat(z1, r))`` (paper eq. 1-3). The net's output layer is
zero-initialised, so every coupling starts as the identity map.

The Transformer attends only within a band (|i - j| <= band // 2) and knows
positions only through a learned bias per head and relative offset: the
output at frame t depends on a fixed window of frames around t and not on
where the clip starts. That is what makes chunked passes over a long clip
equal to one pass.

Reference: Dinh et al. 2015, "NICE" (additive coupling); Vaswani et al.
2017, "Attention is all you need" (encoder block); Shaw et al. 2018,
"Self-attention with relative position representations".
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from msxfer.model.config import FlowConfig


class LocalSelfAttention(nn.Module):
    """Multi-head self-attention restricted to a band, with relative position bias."""

    def __init__(self, width: int, heads: int, band: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.half = band // 2
        self.dropout = dropout
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        # One bias per head per offset j - i in [-half, half].
        self.rel_bias = nn.Parameter(torch.zeros(heads, 2 * self.half + 1))
        self._cache: tuple | None = None  # (key, mask) for inference without gradients

    def mask(self, frames: int, like: Tensor) -> Tensor:
        """Additive float mask (1, H, T, T): relative bias in the band, -inf outside.

        Building it dominated inference on long clips (every chunk of every step rebuilt the same
        T x T mask), so without gradients it is kept for the next calls of the same or a smaller size.
        """
        if torch.is_grad_enabled():
            return self._build_mask(frames, like)
        key = (like.dtype, like.device, self.rel_bias._version, self.rel_bias.data_ptr())
        if self._cache is None or self._cache[0] != key or self._cache[1].shape[-1] < frames:
            self._cache = (key, self._build_mask(frames, like))
        # the mask depends on j - i only, so a smaller clip's mask is the top-left block of a larger one
        return self._cache[1][..., :frames, :frames]

    def _build_mask(self, frames: int, like: Tensor) -> Tensor:
        pos = torch.arange(frames, device=like.device)
        offset = pos[None, :] - pos[:, None]  # (T, T), key minus query
        inside = offset.abs() <= self.half
        bias = self.rel_bias[:, offset.clamp(-self.half, self.half) + self.half]  # (H, T, T)
        neg_inf = torch.tensor(float("-inf"), dtype=like.dtype, device=like.device)
        return torch.where(inside, bias.to(like.dtype), neg_inf)[None]

    def forward(self, h: Tensor, padding: Padding | None = None) -> Tensor:
        """(B, T, W) -> (B, T, W); ``padding``: which frames of a padded batch are real."""
        b, t, w = h.shape
        q, k, v = self.qkv(h).reshape(b, t, 3, self.heads, w // self.heads).unbind(2)
        q, k, v = (a.transpose(1, 2) for a in (q, k, v))  # (B, H, T, W/H)
        p = self.dropout if self.training else 0.0
        mask = self.mask(t, q)
        if padding is not None:
            mask = mask + padding.key_bias  # (B, H, T, T)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p)
        return self.proj(out.transpose(1, 2).reshape(b, t, w))


PAD_SCORE = -1e4  # added to attention scores of padding keys: exp() of it is exactly 0, never NaN


class Padding:
    """Which frames of a zero-padded batch (B, ., T) are real: the first ``lengths[b]`` of each.

    Built once per pass and handed to every coupling: attention adds ``key_bias`` to its scores,
    so no real frame attends to padding (its weight is exactly 0); a finite bias rather than -inf
    keeps the padding frames' own rows finite, since 0 * NaN would reach the real frames. The conv
    net zeroes padding with ``keep``, which is what its own zero padding at a sequence's end reads."""

    def __init__(self, lengths: Tensor, frames: int, like: Tensor) -> None:
        real = torch.arange(frames, device=like.device)[None] < lengths.to(like.device)[:, None]  # (B, T)
        self.key_bias = torch.where(real, 0.0, PAD_SCORE).to(like.dtype)[:, None, None, :]  # (B, 1, 1, T)
        self.keep = real[:, None].to(like.dtype)  # (B, 1, T)


class EncoderBlock(nn.Module):
    """Pre-LN Transformer encoder block: x + attn(LN(x)), then x + FFN(LN(x))."""

    def __init__(self, width: int, heads: int, ff: int, band: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width)
        self.attn = LocalSelfAttention(width, heads, band, dropout)
        self.norm2 = nn.LayerNorm(width)
        self.ffn = nn.Sequential(
            nn.Linear(width, ff), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ff, width)
        )
        self.drop = nn.Dropout(dropout)

    def forward(self, h: Tensor, padding: Padding | None = None) -> Tensor:
        """(B, T, W) -> (B, T, W)."""
        h = h + self.drop(self.attn(self.norm1(h), padding))
        return h + self.drop(self.ffn(self.norm2(h)))


class TransformerNet(nn.Module):
    """(B, Cin, T) -> (B, Cout, T): Linear in, local encoder blocks, LN, zero Linear out."""

    def __init__(self, cin: int, cout: int, cfg: FlowConfig) -> None:
        super().__init__()
        self.inp = nn.Linear(cin, cfg.width)
        self.blocks = nn.ModuleList(
            EncoderBlock(cfg.width, cfg.heads, cfg.ff, cfg.band, cfg.dropout)
            for _ in range(cfg.layers)
        )
        self.norm = nn.LayerNorm(cfg.width)
        self.out = nn.Linear(cfg.width, cout)
        _zero(self.out)
        self.receptive_field = cfg.layers * (cfg.band // 2)

    def forward(self, x: Tensor, padding: Padding | None = None) -> Tensor:
        h = self.inp(x.transpose(1, 2))  # (B, T, W)
        for block in self.blocks:
            h = block(h, padding)
        return self.out(self.norm(h)).transpose(1, 2)  # (B, Cout, T)


class ConvNet(nn.Module):
    """(B, Cin, T) -> (B, Cout, T): ``layers`` x (Conv1d k=3 + ReLU), zero Conv1d k=1 out."""

    def __init__(self, cin: int, cout: int, cfg: FlowConfig) -> None:
        super().__init__()
        stack: list[nn.Module] = []
        for i in range(cfg.layers):
            stack += [nn.Conv1d(cin if i == 0 else cfg.width, cfg.width, 3, padding=1), nn.ReLU()]
            if cfg.dropout > 0:
                stack.append(nn.Dropout(cfg.dropout))
        self.body = nn.Sequential(*stack)
        self.out = nn.Conv1d(cfg.width if cfg.layers else cin, cout, 1)
        _zero(self.out)
        # Each kernel-3 conv reaches one frame further on each side.
        self.receptive_field = cfg.layers

    def forward(self, x: Tensor, padding: Padding | None = None) -> Tensor:
        if padding is None:
            return self.out(self.body(x))
        for layer in self.body:  # padding read as zeros, as a sequence's own end is by padding=1
            x = layer(x * padding.keep) if isinstance(layer, nn.Conv1d) else layer(x)
        return self.out(x)


def _zero(layer: nn.Module) -> None:
    """Zero weight and bias so the coupling starts as the identity."""
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)


def make_coupling_net(cin: int, cout: int, cfg: FlowConfig) -> nn.Module:
    """The net named by ``cfg.coupling``; it has ``out`` (zero-init) and ``receptive_field``."""
    nets = {"transformer": TransformerNet, "conv": ConvNet}
    return nets[cfg.coupling](cin, cout, cfg)


class AdditiveCoupling(nn.Module):
    """``z1, z2 = split(x); z2' = z2 + net(concat(z1, r)); y = concat(z1, z2')``.

    x: (B, C', T'), r: (B, Cr', T') the condition at the flow's time resolution
    (None when the config has no condition channels).
    """

    def __init__(self, cfg: FlowConfig) -> None:
        super().__init__()
        channels = cfg.flow_channels
        self.split = channels // 2
        self.cond_channels = cfg.flow_cond_channels
        self.net = make_coupling_net(self.split + self.cond_channels, channels - self.split, cfg)

    @property
    def receptive_field(self) -> int:
        """Frames on each side that one output frame depends on."""
        return self.net.receptive_field

    def _shift(self, z1: Tensor, r: Tensor | None, padding: Padding | None) -> Tensor:
        if self.cond_channels:
            z1 = torch.cat([z1, r], dim=1)  # (B, C'/2 + Cr', T')
        return self.net(z1) if padding is None else self.net(z1, padding)

    def forward(self, x: Tensor, r: Tensor | None = None, padding: Padding | None = None) -> Tensor:
        """(B, C', T') -> (B, C', T'); ``padding``: which frames of a padded batch are real."""
        z1, z2 = x[:, : self.split], x[:, self.split :]
        return torch.cat([z1, z2 + self._shift(z1, r, padding)], dim=1)

    def inverse(self, y: Tensor, r: Tensor | None = None, padding: Padding | None = None) -> Tensor:
        """(B, C', T') -> (B, C', T'); z1 passed through unchanged, so the shift is recomputable."""
        z1, z2 = y[:, : self.split], y[:, self.split :]
        return torch.cat([z1, z2 - self._shift(z1, r, padding)], dim=1)
