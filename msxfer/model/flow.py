"""The motion-oriented projection flow network (M-PFN).

x (B, C, T) features at the model's fps and r (B, Cr, T) the root-trajectory
control signal -> temporal op (nearest-neighbour x2 by default) -> K flow
steps (ActNorm -> InvConv1x1 -> AdditiveCoupling) -> z (B, C', T').

The inverse runs the steps backwards and undoes the temporal op; for the
x2 doubling that averages each frame pair, i.e. projects onto sequences the
doubling can produce. Long clips go through ``encode_chunked`` /
``decode_chunked``, which equal one pass because every step is local in time.

Reference: An et al. 2021, "ArtFlow: Unbiased image style transfer via
reversible neural flows" (projection flow network); Kingma & Dhariwal 2018,
"Glow" (flow step).
"""

from __future__ import annotations

from typing import Iterator

import torch
from torch import Tensor, nn

from msxfer.model.config import FlowConfig
from msxfer.model.coupling import AdditiveCoupling
from msxfer.model.layers import ActNorm, InvConv1x1
from msxfer.model.temporal import make_temporal


class FlowStep(nn.Module):
    """ActNorm -> InvConv1x1 -> AdditiveCoupling on (B, C', T') with condition (B, Cr', T')."""

    def __init__(self, cfg: FlowConfig) -> None:
        super().__init__()
        self.actnorm = ActNorm(cfg.flow_channels, cfg.actnorm_min_std)
        self.invconv = InvConv1x1(cfg.flow_channels)
        self.coupling = AdditiveCoupling(cfg)

    def forward(self, x: Tensor, r: Tensor | None) -> Tensor:
        return self.coupling(self.invconv(self.actnorm(x)), r)

    def inverse(self, y: Tensor, r: Tensor | None) -> Tensor:
        return self.actnorm.inverse(self.invconv.inverse(self.coupling.inverse(y, r)))


class MPFN(nn.Module):
    """The invertible flow G: ``forward`` encodes, ``inverse`` decodes.

    Shapes: x (B, C, T), r (B, Cr, T) at the model's fps; z (B, C', T') with
    (C', T') = (C, 2T) for "interpolate", (2C, T/2) for "squeeze", (C, T) for "none".
    """

    def __init__(self, cfg: FlowConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.temporal = make_temporal(cfg.temporal)
        self.steps = nn.ModuleList(FlowStep(cfg) for _ in range(cfg.steps))

    # ----- one pass -------------------------------------------------------

    def forward(self, x: Tensor, r: Tensor | None = None) -> Tensor:
        """Encode x (B, C, T) conditioned on r (B, Cr, T) -> z (B, C', T')."""
        self._check(x, r, self.cfg.channels, x.shape[-1], x.shape[-1])
        z = self.temporal.to_flow(x)
        rf = self._cond_to_flow(r)
        for step in self.steps:
            z = step(z, rf)
        return z

    def inverse(self, z: Tensor, r: Tensor | None = None) -> Tensor:
        """Decode z (B, C', T') with the ORIGINAL condition r (B, Cr, T) -> x (B, C, T)."""
        frames = self._model_frames(z, r)
        self._check(z, r, self.cfg.flow_channels, self.temporal.flow_frames(frames), frames)
        rf = self._cond_to_flow(r)
        for step in reversed(self.steps):
            z = step.inverse(z, rf)
        return self.temporal.from_flow(z)

    def project(self, x2: Tensor) -> Tensor:
        """(B, C', T') -> (B, C', T'): average each frame pair and repeat it (interpolate);
        the identity for the other temporal ops, whose every sequence is valid."""
        return self.temporal.project(x2)

    @torch.no_grad()
    def initialise(self, x: Tensor, r: Tensor | None = None) -> None:
        """Data-dependent ActNorm init on a batch x (B, C, T), r (B, Cr, T).

        One forward pass in training mode: each step's ActNorm initialises on
        the output of the previous step. Re-initialises even if already done.
        """
        for step in self.steps:
            step.actnorm.initialised.fill_(False)
        was_training = self.training
        self.train()
        self(x, r)
        self.train(was_training)

    # ----- chunked passes for long clips -----------------------------------

    def receptive_field(self) -> int:
        """Flow frames on each side of an output frame that it depends on."""
        return sum(step.coupling.receptive_field for step in self.steps)

    def encode_chunked(self, x: Tensor, r: Tensor | None, chunk: int) -> Tensor:
        """``forward`` in overlapping chunks of ``chunk`` model frames; equal to one pass,
        time and memory linear in T. x (B, C, T), r (B, Cr, T) -> z (B, C', T')."""
        frames = x.shape[-1]
        self._check(x, r, self.cfg.channels, frames, frames)
        pieces = []
        for a, b, lo, hi in self._windows(frames, chunk):
            z = self(x[..., a:b], _cut(r, a, b))
            pieces.append(z[..., self.temporal.flow_slice(lo, hi)])
        return torch.cat(pieces, dim=-1)

    def decode_chunked(self, z: Tensor, r: Tensor | None, chunk: int) -> Tensor:
        """``inverse`` in overlapping chunks of ``chunk`` model frames; equal to one pass.
        z (B, C', T'), r (B, Cr, T) -> x (B, C, T)."""
        frames = self._model_frames(z, r)
        self._check(z, r, self.cfg.flow_channels, self.temporal.flow_frames(frames), frames)
        pieces = []
        for a, b, lo, hi in self._windows(frames, chunk):
            x = self.inverse(z[..., self.temporal.flow_slice(a, b)], _cut(r, a, b))
            pieces.append(x[..., lo:hi])
        return torch.cat(pieces, dim=-1)

    def _windows(self, frames: int, chunk: int) -> Iterator[tuple[int, int, int, int]]:
        """Model-frame windows [a, b) = chunk [start, stop) plus a receptive-field margin
        on each side (clipped to the clip), with the chunk's place [lo, hi) in the window."""
        chunk = self._check_chunk(chunk)
        margin = self.temporal.model_margin(self.receptive_field())
        for start in range(0, frames, chunk):
            stop = min(start + chunk, frames)
            a, b = max(0, start - margin), min(frames, stop + margin)
            yield a, b, start - a, stop - a

    def _check_chunk(self, chunk: int) -> int:
        if not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1:
            raise ValueError(f"chunk={chunk!r} must be a positive integer")
        if self.cfg.temporal == "squeeze":
            if chunk < 2:
                raise ValueError(f"chunk={chunk} must be >= 2 for temporal='squeeze'")
            chunk -= chunk % 2  # keep chunk boundaries on frame pairs
        return chunk

    # ----- shape checks ----------------------------------------------------

    def _cond_to_flow(self, r: Tensor | None) -> Tensor | None:
        return self.temporal.to_flow(r) if self.cfg.cond_channels else None

    def _model_frames(self, z: Tensor, r: Tensor | None) -> int:
        """Model-frame count T of a latent z (B, C', T'), taken from r when there is one."""
        return r.shape[-1] if r is not None else self.temporal.model_frames(z.shape[-1])

    def _check(
        self, t: Tensor, r: Tensor | None, channels: int, t_frames: int, frames: int
    ) -> None:
        """Raise ValueError unless t is (B, channels, t_frames) and r is (B, Cr, frames)."""
        if t.dim() != 3 or t.shape[1] != channels or t.shape[2] != t_frames:
            raise ValueError(
                f"input has shape {tuple(t.shape)}, expected (B, {channels}, {t_frames})"
            )
        self.temporal.check_frames(frames)
        cr = self.cfg.cond_channels
        if cr == 0:
            if r is not None:
                raise ValueError("this flow has cond_channels=0 but a condition r was given")
            return
        if r is None:
            raise ValueError(f"this flow needs a condition r of shape (B, {cr}, {frames})")
        if r.dim() != 3 or tuple(r.shape) != (t.shape[0], cr, frames):
            raise ValueError(
                f"r has shape {tuple(r.shape)}, expected ({t.shape[0]}, {cr}, {frames}) "
                f"to match the input of shape {tuple(t.shape)}"
            )


def _cut(r: Tensor | None, a: int, b: int) -> Tensor | None:
    return None if r is None else r[..., a:b]
