"""Rotations over time without jitter: a Gaussian smoothing and a C1 resampling of unit quaternions.

The pipeline smooths the model's change (``pipeline._change``: a rotation per joint per model
frame) and resamples it onto the content's frames with a Catmull-Rom cubic. The network's output
wobbles a little from frame to frame, and linear interpolation (slerp) between 30 fps samples
kinks the change every few frames of a 120 fps take: together they multiplied the joints' jerk
(third derivative of position) by 10.5 on the Xia validation clips at strength 1 (``evaluate``), where the content's own motion, to which
the change is applied, keeps all its detail.

Both work on the quaternions' components (each sequence first put on one hemisphere, frame to
frame), then normalise: for the changes a style makes (rotations well below 180 degrees between
neighbouring frames) that is as good as working on the sphere itself, and a constant rotation (the
identity of strength 0, a held joint) comes back as it went in.
"""
from __future__ import annotations

import numpy as np

from . import rotations as rot


def continuous(q: np.ndarray) -> np.ndarray:
    """``q (T, ...,  4)`` with each frame's sign flipped where needed to lie on the previous
    frame's hemisphere (the same rotations)."""
    if len(q) < 2:
        return q
    flip = np.sum(q[1:] * q[:-1], axis=-1, keepdims=True) < 0
    sign = np.concatenate([np.ones_like(flip[:1], dtype=float), np.where(np.cumsum(flip, axis=0) % 2, -1.0, 1.0)])
    return q * sign


def smooth_rotations(q: np.ndarray, sigma: float) -> np.ndarray:
    """Unit quaternions ``q (T, ..., 4)`` smoothed over time by a Gaussian of ``sigma`` frames
    (edges held: the first and last frames repeated), renormalised; ``q`` itself for ``sigma <= 0``
    or a single frame."""
    if sigma <= 0 or len(q) < 2:
        return q
    q = continuous(q)
    r = int(np.ceil(3.0 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(q[:1], r, axis=0), q, np.repeat(q[-1:], r, axis=0)])
    out = k[0] * pad[:len(q)]
    for i in range(1, len(k)):
        out += k[i] * pad[i:i + len(q)]
    return rot.normalize(out)


def sample_rotations_cubic(q: np.ndarray, frame_time: float, times: np.ndarray) -> np.ndarray:
    """Unit quaternions ``q (T, J, 4)`` at ``frame_time`` spacing sampled at ``times (N,)`` by a
    Catmull-Rom cubic through the frames (C1: no kink at a frame; ends held), renormalised. At a
    frame's own time it returns that frame."""
    t = q.shape[0]
    f = np.clip(np.asarray(times, dtype=float) / frame_time, 0.0, max(t - 1, 0))
    i1 = np.minimum(np.floor(f).astype(np.int64), max(t - 2, 0))
    u = (f - i1)[:, None, None]
    if len(i1) == 0:
        return np.empty((0,) + q.shape[1:])
    lo, hi = max(int(i1.min()) - 1, 0), min(int(i1.max()) + 3, t)  # only the frames these times need
    q, i1 = continuous(q[lo:hi]), i1 - lo
    p0, p1 = q[np.maximum(i1 - 1, 0)], q[i1]
    p2, p3 = q[np.minimum(i1 + 1, hi - lo - 1)], q[np.minimum(i1 + 2, hi - lo - 1)]
    out = p1 + u * (0.5 * (p2 - p0) + u * ((p0 - 2.5 * p1 + 2.0 * p2 - 0.5 * p3)
                                           + u * (1.5 * (p1 - p2) + 0.5 * (p3 - p0))))
    return rot.normalize(out)
