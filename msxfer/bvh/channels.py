"""Channel values (degrees, file units) <-> rotations and translations, vectorised per rotation order."""
from __future__ import annotations

import functools


import numpy as np

from .. import rotations as rot
from ..motion import POSITION_CHANNELS, ROTATION_CHANNELS, Skeleton

_CONVERT_ROWS = 1024  # frames per piece when converting rotations (bounds temporary memory)

_QUARTER_DEG = np.pi / 720.0  # degrees -> quarter angle in radians


@functools.lru_cache(maxsize=256)
def _layout(channels: tuple[tuple[str, ...], ...]):
    """Column bookkeeping of a channel layout, shared by every file with that layout.

    Returns ``(n_channels, groups, pos_dst, pos_src)``: ``groups`` lists, per rotation order, the
    joints ``(n,)`` with that order and their angle columns ``(n, 3)`` in order; position channel
    ``pos_src[m]`` goes to element ``pos_dst[m]`` of the flattened ``(J * 3)`` translations.
    """
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    pos_dst, pos_src = [], []
    col = 0
    for j, chans in enumerate(channels):
        cols = {c: col + i for i, c in enumerate(chans)}
        col += len(chans)
        for axis, c in enumerate(POSITION_CHANNELS):
            if c in cols:
                pos_dst.append(3 * j + axis)
                pos_src.append(cols[c])
        order = "".join(c[0] for c in chans if c in ROTATION_CHANNELS)
        if order:
            joints, angle_cols = by_order.setdefault(order, ([], []))
            joints.append(j)
            angle_cols.append([cols[a + "rotation"] for a in order])
    groups = tuple((order, np.array(js, dtype=np.intp), np.array(cs, dtype=np.intp).reshape(-1, 3))
                   for order, (js, cs) in by_order.items())
    return col, groups, np.array(pos_dst, dtype=np.intp), np.array(pos_src, dtype=np.intp)


def channels_to_pose(skeleton: Skeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Channel values ``(T, C)`` (degrees, file units) -> rotations ``(T, J, 4)``, translations ``(T, J, 3)``."""
    values = np.asarray(values, dtype=np.float64)
    t, j = values.shape[0], skeleton.n_joints
    rotations, translations = np.empty((t, j, 4)), np.empty((t, j, 3))
    _convert_into(skeleton, values, rotations, translations)
    return rotations, translations


def _convert_into(skeleton: Skeleton, values: np.ndarray, rotations: np.ndarray,
                  translations: np.ndarray) -> None:
    n_channels, groups, pos_dst, pos_src = _layout(tuple(skeleton.channels))
    t, j = values.shape[0], skeleton.n_joints
    if values.ndim != 2 or values.shape[1] != n_channels:
        raise ValueError(f"values have shape {values.shape}, the channels need (T, {n_channels})")
    if sum(len(g[1]) for g in groups) < j:
        rotations[:] = (1.0, 0.0, 0.0, 0.0)
    translations[:] = skeleton.offsets
    if len(pos_dst):
        translations.reshape(t, j * 3)[:, pos_dst] = values[:, pos_src]
    for start in range(0, t, _CONVERT_ROWS):
        stop = min(start + _CONVERT_ROWS, t)
        piece = values[start:stop]
        for order, joints, cols in groups:
            g = len(joints)
            # tangents of the quarter angles, angle-major: (n, 3, g)
            tq = np.take(piece, cols.T.ravel(), axis=1)
            tq *= _QUARTER_DEG
            np.tan(tq, out=tq)
            c, s = rot._cos_sin_of_tan(tq)
            c, s = c.reshape(-1, 3, g), s.reshape(-1, 3, g)
            if g == j:
                rot._half_cs_to_quat(c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2], order,
                                     out=rotations[start:stop])
            else:
                rotations[start:stop, joints] = rot._half_cs_to_quat(
                    c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2], order)


def pose_to_channels(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Inverse of ``channels_to_pose``: channel values ``(T, C)``, Euler angles continuous in time."""
    pieces = list(_channel_pieces(skeleton, rotations, translations, _CONVERT_ROWS))
    if len(pieces) == 1:
        return pieces[0][1]
    return np.concatenate([p for _, p in pieces]) if pieces else \
        np.empty((0, _layout(tuple(skeleton.channels))[0]))


def _channel_pieces(skeleton: Skeleton, rotations, translations, rows: int):
    """``(start, values)`` for consecutive pieces of ``rows`` frames; continuous across pieces."""
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    n_channels, groups, pos_dst, pos_src = _layout(tuple(skeleton.channels))
    t, j = rotations.shape[0], skeleton.n_joints
    if rotations.shape != (t, j, 4) or translations.shape != (t, j, 3):
        raise ValueError(f"rotations {rotations.shape} and translations {translations.shape} do not "
                         f"fit {t} frames of {j} joints")
    previous: dict[str, np.ndarray] = {}
    for start in range(0, t, rows):
        stop = min(start + rows, t)
        out = np.empty((stop - start, n_channels))
        if len(pos_dst):
            out[:, pos_src] = translations[start:stop].reshape(stop - start, j * 3)[:, pos_dst]
        for order, joints, cols in groups:
            q = rotations[start:stop] if len(joints) == j else rotations[start:stop, joints]
            euler = rot.continuous_euler(rot.quat_to_euler(q, order), axis=0,
                                         previous=previous.get(order))
            previous[order] = euler[-1].copy()
            euler *= 180.0 / np.pi
            out[:, cols] = euler
        yield start, out


# ---------------------------------------------------------------------------------------- writing


