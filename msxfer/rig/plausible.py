"""Plausibility of a styled output against its content, on the file's own skeleton and axes.

Figures (all per clip): ``tilt_median``/``tilt_max`` degrees between the content's and the
output's torso (hips to head), ``move_max``/``move_median`` the largest joint displacement per
frame in body heights, ``sink`` how far the output's lowest joint goes below the content's lowest
point (body heights), ``change`` the mean joint displacement (body heights).
"""
from __future__ import annotations

import numpy as np

from ..motion import Motion, world_positions
from .axes import Axes
from .roles import Roles


def plausibility(content: Motion, output: Motion, roles: Roles, axes: Axes) -> dict[str, float]:
    """The figures above for ``output`` against ``content`` (same skeleton and frames)."""
    pc, po = world_positions(content), world_positions(output)
    hips, head = roles.joints["hips"], roles.joints["head"]
    tc, to = pc[:, head] - pc[:, hips], po[:, head] - po[:, hips]
    cos = np.sum(tc * to, axis=-1) / np.maximum(np.linalg.norm(tc, axis=-1) * np.linalg.norm(to, axis=-1), 1e-12)
    tilt = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    move = np.linalg.norm(po - pc, axis=-1) / axes.height  # (T, J)
    ground = (pc @ axes.up).min()
    return dict(tilt_median=float(np.median(tilt)), tilt_max=float(tilt.max()),
                move_median=float(np.median(move.max(axis=1))), move_max=float(move.max()),
                sink=float(max(0.0, ground - (po @ axes.up).min()) / axes.height), change=float(move.mean()))
