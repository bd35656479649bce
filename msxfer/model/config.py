"""The flow's configuration: every size of the M-PFN lives here.

A checkpoint carries ``FlowConfig.to_dict()`` (plain python types only, so
``torch.load(..., weights_only=True)`` can read it) and the model is rebuilt
from the file alone with ``MPFN(FlowConfig.from_dict(d))``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

COUPLINGS = ("transformer", "conv")
TEMPORALS = ("interpolate", "squeeze", "none")


@dataclass(frozen=True)
class FlowConfig:
    """Sizes and options of the M-PFN.

    channels: C, feature channels at the model's fps (e.g. 124 for Xia quaternions).
    cond_channels: Cr, root-trajectory control-signal channels (e.g. 4); 0 = unconditioned.
    steps: K flow steps (paper: 16).
    width: transformer d_model, or conv hidden channels.
    heads: attention heads (paper: 2).
    layers: encoder layers (or conv layers) per coupling net.
    ff: hidden size of the transformer's feed-forward block.
    band: local attention window in flow frames (after the temporal op); frame i
        attends to j where |i - j| <= band // 2.
    dropout: dropout in attention and feed-forward blocks (0 keeps chunking exact in training).
    coupling: "transformer" (paper) or "conv" (kernel-3 Conv1d + ReLU stack).
    temporal: "interpolate" (nearest-neighbour x2 in time, paper), "squeeze"
        ((B, C, T) -> (B, 2C, T/2), ArtFlow/Glow) or "none".
    actnorm_min_std: floor on ActNorm's initial std, so constant channels are not
        amplified (DESIGN.md measured latents of ~400 without it).
    """

    channels: int
    cond_channels: int
    steps: int = 8
    width: int = 64
    heads: int = 2
    layers: int = 1
    ff: int = 128
    band: int = 64
    dropout: float = 0.0
    coupling: str = "transformer"
    temporal: str = "interpolate"
    actnorm_min_std: float = 0.1

    def __post_init__(self) -> None:
        _check_int(self, "channels", minimum=2)
        _check_int(self, "cond_channels", minimum=0)
        for name in ("steps", "width", "heads", "ff", "band"):
            _check_int(self, name, minimum=1)
        _check_int(self, "layers", minimum=0)
        if self.width % self.heads != 0:
            raise ValueError(
                f"width={self.width} must be divisible by heads={self.heads}"
            )
        _check_choice(self, "coupling", COUPLINGS)
        _check_choice(self, "temporal", TEMPORALS)
        if not (isinstance(self.dropout, (int, float)) and 0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout={self.dropout!r} must be a number in [0, 1)")
        std = self.actnorm_min_std
        if not (isinstance(std, (int, float)) and math.isfinite(std) and std > 0):
            raise ValueError(f"actnorm_min_std={std!r} must be a positive finite number")

    @property
    def flow_channels(self) -> int:
        """C', channels inside the flow (doubled by the squeeze)."""
        return 2 * self.channels if self.temporal == "squeeze" else self.channels

    @property
    def flow_cond_channels(self) -> int:
        """Cr', condition channels inside the flow (doubled by the squeeze)."""
        factor = 2 if self.temporal == "squeeze" else 1
        return factor * self.cond_channels

    def to_dict(self) -> dict[str, Any]:
        """Plain-python dict (ints, floats, strs) for a checkpoint."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "FlowConfig":
        """Inverse of ``to_dict``; unknown keys are an error, not silently dropped."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown FlowConfig keys: {', '.join(unknown)}")
        return cls(**data)


def _check_int(cfg: FlowConfig, name: str, minimum: int) -> None:
    value = getattr(cfg, name)
    # bool is an int subclass; True as a size is always a mistake.
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name}={value!r} must be an integer >= {minimum}")


def _check_choice(cfg: FlowConfig, name: str, choices: tuple[str, ...]) -> None:
    value = getattr(cfg, name)
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not one of {', '.join(choices)}")
