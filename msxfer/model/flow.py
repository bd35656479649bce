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
from msxfer.model.coupling import AdditiveCoupling, Padding
from msxfer.model.layers import ActNorm, InvConv1x1
from msxfer.model.temporal import make_temporal


BUCKET = 16  # model frames: batched clips are padded to a multiple of this (see MPFN.encode_batch)
ATTENTION_BUDGET = 1 << 24  # attention-mask entries per batched pass (B * heads * T'^2; 64 MB in float32)


class FlowStep(nn.Module):
    """ActNorm -> InvConv1x1 -> AdditiveCoupling on (B, C', T') with condition (B, Cr', T')."""

    def __init__(self, cfg: FlowConfig) -> None:
        super().__init__()
        self.actnorm = ActNorm(cfg.flow_channels, cfg.actnorm_min_std)
        self.invconv = InvConv1x1(cfg.flow_channels)
        self.coupling = AdditiveCoupling(cfg)

    def forward(self, x: Tensor, r: Tensor | None, padding: Padding | None = None) -> Tensor:
        return self.coupling(self.invconv(self.actnorm(x)), r, padding)

    def inverse(self, y: Tensor, r: Tensor | None, padding: Padding | None = None) -> Tensor:
        return self.actnorm.inverse(self.invconv.inverse(self.coupling.inverse(y, r, padding)))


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

    def forward(self, x: Tensor, r: Tensor | None = None, lengths: Tensor | None = None) -> Tensor:
        """Encode x (B, C, T) conditioned on r (B, Cr, T) -> z (B, C', T').

        ``lengths (B,)``: model frames of each sequence in a padded batch (None: all T). Every
        layer is pointwise in time but attention, which then never reaches past a sequence's end,
        so each sequence is encoded as on its own (``encode_batch``)."""
        self._check(x, r, self.cfg.channels, x.shape[-1], x.shape[-1])
        z = self.temporal.to_flow(x)
        rf = self._cond_to_flow(r)
        pad = self._padding(lengths, z)
        for step in self.steps:
            z = step(z, rf, pad)
        return z

    def inverse(self, z: Tensor, r: Tensor | None = None, lengths: Tensor | None = None) -> Tensor:
        """Decode z (B, C', T') with the ORIGINAL condition r (B, Cr, T) -> x (B, C, T)."""
        frames = self._model_frames(z, r)
        self._check(z, r, self.cfg.flow_channels, self.temporal.flow_frames(frames), frames)
        rf = self._cond_to_flow(r)
        pad = self._padding(lengths, z)
        for step in reversed(self.steps):
            z = step.inverse(z, rf, pad)
        return self.temporal.from_flow(z)

    def _padding(self, lengths: Tensor | None, z: Tensor) -> Padding | None:
        """Model-frame lengths (B,) -> the real flow frames of z (B, C', T'); None when all are real."""
        if lengths is None or bool((lengths == self.temporal.model_frames(z.shape[-1])).all()):
            return None
        flow = torch.tensor([self.temporal.flow_frames(int(n)) for n in lengths])
        return Padding(flow, z.shape[-1], z)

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

    def encode_batch(self, xs: list[Tensor], rs: list[Tensor | None], chunk: int) -> list[Tensor]:
        """Encode clips x (C, T_i) with r (Cr, T_i) -> z (C', T_i'), many at a time.

        Several times faster for short clips than one by one. A clip's result does not depend on
        what it is batched with: each clip up to ``chunk`` frames is padded to a multiple of
        ``BUCKET`` frames and batched only with clips of that padded length (measured: at one
        padded length the Transformer's results are the same to the bit for any batch; the conv
        coupling's are not, so it runs them one at a time); longer clips go through
        ``encode_chunked`` alone."""
        return self._batched(xs, rs, chunk, encode=True)

    def decode_batch(self, zs: list[Tensor], rs: list[Tensor | None], chunk: int) -> list[Tensor]:
        """Decode latents z (C', T_i') with r (Cr, T_i) -> x (C, T_i), batched as ``encode_batch``."""
        return self._batched(zs, rs, chunk, encode=False)

    def _batched(self, items: list[Tensor], rs: list[Tensor | None], chunk: int, encode: bool) -> list[Tensor]:
        frames = [t.shape[-1] if encode else self.temporal.model_frames(t.shape[-1]) for t in items]
        out: list[Tensor | None] = [None] * len(items)
        groups: dict[int, list[int]] = {}
        for i, n in enumerate(frames):
            padded = -(-n // BUCKET) * BUCKET
            if n > chunk or padded > chunk:
                one = None if rs[i] is None else rs[i][None]
                run = self.encode_chunked if encode else self.decode_chunked
                out[i] = run(items[i][None], one, chunk)[0]
            else:
                groups.setdefault(padded, []).append(i)
        for padded, members in sorted(groups.items()):
            per = max(1, ATTENTION_BUDGET // (self.cfg.heads * self.temporal.flow_frames(padded) ** 2))
            if self.cfg.coupling == "conv":  # CPU convolutions change their rounding with the batch size
                per = 1
            for k in range(0, len(members), per):
                part = members[k:k + per]
                for i, res in zip(part, self._padded_pass(items, rs, part, frames, padded, encode)):
                    out[i] = res
        return out  # type: ignore[return-value]

    def _padded_pass(self, items: list[Tensor], rs: list[Tensor | None], part: list[int], frames: list[int],
                     padded: int, encode: bool) -> list[Tensor]:
        """One pass of the clips ``items[part]`` (``frames``: each clip's model frames), zero-padded
        to ``padded`` model frames; each result cut back to its own length."""
        first = items[part[0]]
        width = padded if encode else self.temporal.flow_frames(padded)
        batch = first.new_zeros(len(part), first.shape[0], width)  # (B, C or C', width)
        cond = None if rs[part[0]] is None else first.new_zeros(len(part), rs[part[0]].shape[0], padded)
        for k, i in enumerate(part):
            batch[k, :, : items[i].shape[-1]] = items[i]
            if cond is not None:
                cond[k, :, : frames[i]] = rs[i]
        lengths = torch.tensor([frames[i] for i in part])
        res = self(batch, cond, lengths) if encode else self.inverse(batch, cond, lengths)
        return [res[k, :, : (self.temporal.flow_frames(frames[i]) if encode else frames[i])]
                for k, i in enumerate(part)]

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
