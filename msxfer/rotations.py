"""Rotations as pure vectorised numpy functions.

Convention, stated once for the whole package: a quaternion is an array ``(..., 4)`` ordered
``(w, x, y, z)``, Hamilton product, acting on column vectors as an *active* rotation
(``v' = q v q*``). Matrices act on column vectors (``v' = R @ v``). Euler angles are in radians and
an order string such as ``"ZXY"`` lists the axes in the order of a BVH ``CHANNELS`` line, meaning
``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)`` (intrinsic rotations, the BVH reading). The up axis is +Y.
"""
from __future__ import annotations

import numpy as np

AXES = "XYZ"
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_GIMBAL_EPS = 1e-10


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes the identity."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    ident = np.zeros_like(q)
    ident[..., 0] = 1.0
    return np.where(n > 1e-12, q / np.maximum(n, 1e-12), ident)


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions ``(..., 4)``."""
    return q * np.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of broadcastable ``(..., 4)`` arrays (apply b, then a)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` from unit axes ``(..., 3)`` and angles ``(...)`` in radians."""
    half = 0.5 * np.asarray(angle)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def _axis_quat(axis_index: int, angle: np.ndarray) -> np.ndarray:
    q = np.zeros(np.shape(angle) + (4,))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 1 + axis_index] = np.sin(0.5 * angle)
    return q


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from unit quaternions ``(..., 4)``."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` (w >= 0) from rotation matrices ``(..., 3, 3)``.

    Uses the largest of the four squared components as pivot so it is stable for every angle.
    """
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                     1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    pivot = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(cand, pivot[..., None], -1)[..., 0], 1e-300))
    d21, d02, d10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    s01, s02, s12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    options = np.stack([
        np.stack([s * s, d21, d02, d10], -1),
        np.stack([d21, s * s, s01, s02], -1),
        np.stack([d02, s01, s * s, s12], -1),
        np.stack([d10, s02, s12, s * s], -1),
    ], -2)
    q = np.take_along_axis(options, pivot[..., None, None], -2)[..., 0, :] / (2.0 * s[..., None])
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    return normalize(q)


def euler_to_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """Quaternions ``(..., 4)`` from Euler angles ``(..., 3)`` (radians) in ``order`` (e.g. "ZXY")."""
    _check_order(order)
    q = _axis_quat(AXES.index(order[0]), angles[..., 0])
    for k in (1, 2):
        q = multiply(q, _axis_quat(AXES.index(order[k]), angles[..., k]))
    return q


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Euler angles ``(..., 3)`` (radians, middle angle in [-pi/2, pi/2]) of quaternions ``(..., 4)``.

    At gimbal lock (middle angle at +-90 degrees) the first and last angles are coupled; the last
    one is set to 0 and the first solved exactly from the matrix, so the rotation is always right.
    """
    return matrix_to_euler(to_matrix(normalize(q)), order)


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Euler angles ``(..., 3)`` of rotation matrices ``(..., 3, 3)``; see ``quat_to_euler``."""
    _check_order(order)
    i, j, k = (AXES.index(c) for c in order)
    s = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for cyclic orders (XYZ, YZX, ZXY)
    # cos(b) from the two entries it scales keeps b accurate near +-90 degrees (arcsin does not)
    cos_b = np.hypot(m[..., j, k], m[..., k, k])
    b = np.arctan2(s * m[..., i, k], cos_b)
    locked = cos_b < _GIMBAL_EPS
    a = np.arctan2(-s * m[..., j, k], m[..., k, k])
    c = np.arctan2(-s * m[..., i, j], m[..., i, i])
    if np.any(locked):
        # R = R_i(a) R_j(b) R_k(c) with c := 0; R_j(b) fixes e_j, so R e_j = R_i(a) e_j, and
        # R_i(a) e_j = cos(a) e_j + s sin(a) e_k.
        a_lock = np.arctan2(s * m[..., k, j], m[..., j, j])
        a = np.where(locked, a_lock, a)
        c = np.where(locked, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def unwrap_euler(angles: np.ndarray, axis: int = 0) -> np.ndarray:
    """Remove 360-degree jumps along ``axis`` (time) of Euler angles ``(T, ..., 3)``."""
    if angles.shape[axis] < 2:
        return angles
    return np.unwrap(angles, axis=axis)


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions ``(..., 4)`` at ``t (...)`` in [0, 1].

    Takes the short way (q ~ -q), and falls back to normalised lerp for nearly equal rotations.
    """
    t = np.asarray(t, dtype=float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    safe = np.where(near, 1.0, sin_t)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return normalize(w0 * q0 + w1 * q1)


def make_continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs so that consecutive quaternions along ``axis`` have a non-negative dot product."""
    q = np.moveaxis(q, axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q.copy(), 0, axis)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([np.zeros((1,) + dots.shape[1:], bool), dots < 0], axis=0)
    sign = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)
    return np.moveaxis(q * sign[..., None], 0, axis)


def heading(q: np.ndarray) -> np.ndarray:
    """Yaw part of rotations ``(..., 4)``: the twist about +Y (swing-twist), unit, w >= 0.

    Degenerate only for a half turn about a horizontal axis, where the identity is returned.
    """
    h = np.zeros_like(q)
    h[..., 0] = q[..., 0]
    h[..., 2] = q[..., 2]
    h = normalize(h)
    return h * np.where(h[..., :1] < 0, -1.0, 1.0)


def yaw_angle(q: np.ndarray) -> np.ndarray:
    """Heading angle ``(...)`` in radians about +Y of rotations ``(..., 4)``."""
    h = heading(q)
    return 2.0 * np.arctan2(h[..., 2], h[..., 0])


def yaw_quat(angle: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 4)`` about +Y by ``angle (...)`` radians."""
    return _axis_quat(1, np.asarray(angle, dtype=float))


def _check_order(order: str) -> None:
    if order not in EULER_ORDERS:
        raise ValueError(f"unknown Euler order {order!r}; expected one of {', '.join(EULER_ORDERS)}")
