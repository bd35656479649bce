"""The baseline every flow must beat: AdaIN on the normalised input features, no flow at all.

The baseline is the checkpoint with its flow replaced by the identity (``IdentityFlow``), so its
transfers go through the very same ``transfer`` function: the same features and normaliser, the
same AdaIN and strength dial, the change applied to the content as a per-joint delta, then the
foot lock. Only where AdaIN acts differs: on the input features instead of the latent. Where the
checkpoint moves statistics by style offsets (a ``StyleMap``), the baseline gets offsets of its own,
fitted the same way (``style_offsets.fit_style_map``) on the input statistics of the training files
of the checkpoint's styles; without a style map it is plain AdaIN, as the checkpoint is. Where the
checkpoint has an exemplar bank, the baseline has one of the same files, read as its input features.
"""
from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from ..checkpoint import Checkpoint
from ..exemplar_build import build_bank
from ..data import Labelled
from ..motion import Motion
from ..style_offsets import fit_style_map
from ..pipeline import TransferError, style_from_motions

NAME = "no flow: AdaIN on the input features"


class IdentityFlow(nn.Module):
    """A "flow" that encodes features as they are: ``z = x (B, C, T)``, and decodes ``x = z``."""

    def __init__(self):
        super().__init__()
        # ``transfer`` takes its dtype from the model's first parameter: float64, so the identity is exact
        self.register_parameter("unused", nn.Parameter(torch.zeros(1, dtype=torch.float64), requires_grad=False))

    def encode_chunked(self, x: torch.Tensor, r: torch.Tensor | None, chunk: int) -> torch.Tensor:
        return x

    def decode_chunked(self, z: torch.Tensor, r: torch.Tensor | None, chunk: int) -> torch.Tensor:
        return z

    def encode_batch(self, xs: list[torch.Tensor], rs: list, chunk: int) -> list[torch.Tensor]:
        """Clips ``(C, T_i)`` as they are (``MPFN.encode_batch``'s signature)."""
        return list(xs)

    def decode_batch(self, zs: list[torch.Tensor], rs: list, chunk: int) -> list[torch.Tensor]:
        return list(zs)


def no_flow_checkpoint(ck: Checkpoint, items: list[Labelled], motions: list[Motion] | None) -> Checkpoint:
    """``ck`` with the identity for its flow, and style offsets of the input statistics when ``ck``
    has a style map (fitted on ``motions``, the training files ``items``; unused without one)."""
    base = replace(ck, model=IdentityFlow(), style_map=None, style_bank={}, exemplars=None,
                   extra={**ck.extra, "style_channels": 0}, path=f"{ck.path} ({NAME})")
    if ck.style_map is None:
        return base
    styles = list(ck.style_map.classes)  # the checkpoint's styles: a held-out style stays held out
    contents = sorted({it.content for it in items if it.content})
    mean, std, s_idx, c_idx = [], [], [], []
    for it, m in zip(items, motions or []):
        if it.style not in styles:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                st = style_from_motions([(m, it.path.name)], base)
        except TransferError:  # too short for the model: a transfer could not use it either
            continue
        mean.append(st.mean)
        std.append(st.std)
        s_idx.append(styles.index(it.style))
        c_idx.append(contents.index(it.content) if it.content else -1)
    style_map = fit_style_map(np.stack(mean), np.stack(std), np.array(s_idx), np.array(c_idx), styles, contents)
    base = replace(base, style_map=style_map)
    if ck.exemplars is None:
        return base
    # the checkpoint's exemplar files as the baseline reads them: the same mechanism on the input features
    files = set(ck.exemplars.files)
    kept = [(it, m) for it, m in zip(items, motions or []) if it.path.name in files]
    bank, _ = build_bank(base, [it for it, _ in kept], motions=[m for _, m in kept])
    return replace(base, exemplars=bank)
