"""Temporal operations applied before the flow and undone after it.

``interpolate`` is the paper's choice (section 3.2.2): nearest-neighbour
doubling of frames, so time is never compressed (ArtFlow's squeeze made
motions shake). Its inverse averages each frame pair, which is exact on a
doubled sequence and otherwise projects back onto doubled sequences.

Each op also knows how model frames map to flow frames, which is what the
chunked passes need to cut a long clip.

Reference: An et al. 2021, "ArtFlow: Unbiased image style transfer via
reversible neural flows" (squeeze, projection flow).
"""

from __future__ import annotations

import torch
from torch import Tensor


class Temporal:
    """Contract: ``to_flow`` (B, C, T) -> (B, C', T'); ``from_flow`` undoes it."""

    name = "none"

    def to_flow(self, x: Tensor) -> Tensor:
        """(B, C, T) -> (B, C', T')."""
        return x

    def from_flow(self, z: Tensor) -> Tensor:
        """(B, C', T') -> (B, C, T)."""
        return z

    def project(self, x2: Tensor) -> Tensor:
        """(B, C', T') -> (B, C', T'), nearest sequence that ``to_flow`` can produce."""
        return x2

    def flow_frames(self, frames: int) -> int:
        """T' for a model-frame count T."""
        return frames

    def model_frames(self, flow_frames: int) -> int:
        """T for a flow-frame count T' (inverse of ``flow_frames``)."""
        return flow_frames

    def model_margin(self, flow_margin: int) -> int:
        """Model frames that cover ``flow_margin`` flow frames on one side."""
        return flow_margin

    def flow_slice(self, start: int, stop: int) -> slice:
        """Flow frames of the model frames [start, stop)."""
        return slice(start, stop)

    def check_frames(self, frames: int) -> None:
        """Raise ValueError if a clip of ``frames`` model frames can't be processed."""


class Interpolate(Temporal):
    """Nearest-neighbour x2 in time: frame t -> flow frames 2t, 2t + 1."""

    name = "interpolate"

    def to_flow(self, x: Tensor) -> Tensor:
        return torch.repeat_interleave(x, 2, dim=-1)  # (B, C, 2T)

    def from_flow(self, z: Tensor) -> Tensor:
        b, c, t2 = z.shape
        return z.reshape(b, c, t2 // 2, 2).mean(dim=-1)  # (B, C, T)

    def project(self, x2: Tensor) -> Tensor:
        return self.to_flow(self.from_flow(x2))

    def flow_frames(self, frames: int) -> int:
        return 2 * frames

    def model_frames(self, flow_frames: int) -> int:
        return flow_frames // 2

    def model_margin(self, flow_margin: int) -> int:
        return (flow_margin + 1) // 2

    def flow_slice(self, start: int, stop: int) -> slice:
        return slice(2 * start, 2 * stop)


class Squeeze(Temporal):
    """Glow/ArtFlow squeeze: frames (2u, 2u + 1) of channel c -> channels (2c, 2c + 1) at frame u."""

    name = "squeeze"

    def to_flow(self, x: Tensor) -> Tensor:
        b, c, t = x.shape
        self.check_frames(t)
        x = x.reshape(b, c, t // 2, 2).permute(0, 1, 3, 2)  # (B, C, 2, T/2)
        return x.reshape(b, 2 * c, t // 2)

    def from_flow(self, z: Tensor) -> Tensor:
        b, c2, u = z.shape
        z = z.reshape(b, c2 // 2, 2, u).permute(0, 1, 3, 2)  # (B, C, T/2, 2)
        return z.reshape(b, c2 // 2, 2 * u)

    def flow_frames(self, frames: int) -> int:
        return frames // 2

    def model_frames(self, flow_frames: int) -> int:
        return 2 * flow_frames

    def model_margin(self, flow_margin: int) -> int:
        return 2 * flow_margin

    def flow_slice(self, start: int, stop: int) -> slice:
        return slice(start // 2, stop // 2)

    def check_frames(self, frames: int) -> None:
        if frames % 2 != 0:
            raise ValueError(
                f"temporal='squeeze' needs an even number of frames, got T={frames}"
            )


def make_temporal(name: str) -> Temporal:
    """The op named by ``FlowConfig.temporal``."""
    ops = {"none": Temporal, "interpolate": Interpolate, "squeeze": Squeeze}
    if name not in ops:
        raise ValueError(f"unknown temporal op {name!r}; expected one of {', '.join(ops)}")
    return ops[name]()
