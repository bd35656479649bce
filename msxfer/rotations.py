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
_GIMBAL_EPS = 1e-12


def norm(x: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """``np.linalg.norm(x, axis=-1)``: the same sum of squares and square root, so the same bits,
    without its argument handling (most of its cost on arrays of a few hundred rows)."""
    x = np.asarray(x)
    if x.dtype.kind != "f":
        return np.linalg.norm(x, axis=-1, keepdims=keepdims)
    return np.sqrt(np.add.reduce(x * x, axis=-1, keepdims=keepdims))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of broadcastable ``(..., 3)`` arrays, term for term (the same bits), written out."""
    a, b = np.asarray(a), np.asarray(b)
    a0, a1, a2, b0, b1, b2 = a[..., 0], a[..., 1], a[..., 2], b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.result_type(a, b))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes the identity."""
    n = norm(q, keepdims=True)
    ident = np.zeros_like(q)
    ident[..., 0] = 1.0
    return np.where(n > 1e-12, q / np.maximum(n, 1e-12), ident)


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions ``(..., 4)``."""
    return q * np.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of broadcastable ``(..., 4)`` arrays (apply b, then a)."""
    a, b = np.asarray(a), np.asarray(b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    # written into one preallocated array: np.stack of four temporaries cost as much as the sums
    shape = a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape)
    out = np.empty(shape, dtype=np.result_type(a, b))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``: ``v + w t + u x t``, ``t = 2 u x v``.

    The cross products are written out (np.cross on small arrays is mostly overhead); the
    arithmetic is np.cross's, term for term, so the results are the same to the bit."""
    q, v = np.asarray(q), np.asarray(v)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    lead = q.shape[:-1] if q.shape[:-1] == v.shape[:-1] else np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    out = np.empty(lead + (3,), dtype=np.result_type(q, v))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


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
    c, s = _cos_sin(0.5 * np.asarray(angles, dtype=np.float64))
    return _euler_half_to_quat(c, s, order)


def _cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cos(x), sin(x)`` from one ``tan(x / 2)`` (numpy's float64 sin and cos are each several
    times slower than tan; the rational forms are accurate to a few ulp for every ``x``)."""
    return _cos_sin_of_tan(np.tan(0.5 * x))


def _cos_sin_of_tan(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cos(x), sin(x)`` from ``t = tan(x / 2)``; ``t`` is overwritten."""
    t2 = t * t
    r = t2 + 1.0
    np.reciprocal(r, out=r)
    t *= r
    t += t  # sin = 2t / (1 + t^2)
    np.subtract(1.0, t2, out=t2)
    t2 *= r  # cos = (1 - t^2) / (1 + t^2)
    return t2, t


def _euler_half_to_quat(c: np.ndarray, s: np.ndarray, order: str) -> np.ndarray:
    """Closed form of ``R_i(a) R_j(b) R_k(c)`` from the cosines/sines ``(..., 3)`` of the half angles."""
    return _half_cs_to_quat(c[..., 0], c[..., 1], c[..., 2], s[..., 0], s[..., 1], s[..., 2], order)


def _half_cs_to_quat(c1, c2, c3, s1, s2, s3, order: str, out: np.ndarray | None = None) -> np.ndarray:
    """Quaternions ``(..., 4)`` of ``R_i(a) R_j(b) R_k(c)`` from cosines and sines of the half angles.

    With ``e = +1`` for cyclic orders and ``-1`` otherwise:
    ``w = c1c2c3 - e s1s2s3, q_i = s1c2c3 + e c1s2s3, q_j = c1s2c3 - e s1c2s3, q_k = c1c2s3 + e s1s2c3``.
    """
    i, j, k = (AXES.index(a) for a in order)
    cc, ss, sc, cs = c1 * c2, s1 * s2, s1 * c2, c1 * s2
    q = np.empty(np.shape(cc) + (4,)) if out is None else out
    if (j - i) % 3 == 1:
        np.subtract(cc * c3, ss * s3, out=q[..., 0])
        np.add(sc * c3, cs * s3, out=q[..., 1 + i])
        np.subtract(cs * c3, sc * s3, out=q[..., 1 + j])
        np.add(cc * s3, ss * c3, out=q[..., 1 + k])
    else:
        np.add(cc * c3, ss * s3, out=q[..., 0])
        np.subtract(sc * c3, cs * s3, out=q[..., 1 + i])
        np.add(cs * c3, sc * s3, out=q[..., 1 + j])
        np.subtract(cc * s3, ss * c3, out=q[..., 1 + k])
    return q


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Euler angles ``(..., 3)`` (radians, middle angle in [-pi/2, pi/2]) of quaternions ``(..., 4)``.

    Any non-zero length works (the matrix is formed homogeneously, so ``q`` need not be unit);
    ``q`` and ``-q`` give the same angles and the zero quaternion gives zeros (the identity). The
    first angle comes from the matrix and the last is then solved from ``R_i(a)^T R`` (M. Day,
    "Converting a rotation matrix to Euler angles and back"), so the angles reproduce the rotation
    to rounding error even next to gimbal lock. At gimbal lock (middle angle at +-90 degrees) the
    first and last angles are coupled; the last one is then 0.
    """
    _check_order(order)
    q = np.asarray(q, dtype=np.float64)
    i, j, k = (AXES.index(c) for c in order)
    w, v = q[..., 0], (q[..., 1], q[..., 2], q[..., 3])
    sq = [v[0] * v[0], v[1] * v[1], v[2] * v[2]]
    ww = w * w
    norm2 = ww + sq[0] + sq[1] + sq[2]

    def entry(r: int, c: int) -> np.ndarray:
        # the rotation matrix times |q|^2
        if r == c:
            return (ww + sq[r]) - (sq[(r + 1) % 3] + sq[(r + 2) % 3])
        t = 3 - r - c
        rc, wt = v[r] * v[c], w * v[t]
        # R[r, c] = 2 (q_r q_c - w q_t) when (r, c, t) is cyclic, else 2 (q_r q_c + w q_t)
        return 2.0 * (rc - wt) if (c - r) % 3 == 1 else 2.0 * (rc + wt)

    return _euler_from_entries(entry, i, j, k, norm2)


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Euler angles ``(..., 3)`` of rotation matrices ``(..., 3, 3)``; see ``quat_to_euler``."""
    _check_order(order)
    m = np.asarray(m, dtype=np.float64)
    i, j, k = (AXES.index(c) for c in order)
    return _euler_from_entries(lambda r, c: m[..., r, c], i, j, k, 1.0)


def _euler_from_entries(entry, i: int, j: int, k: int, scale) -> np.ndarray:
    """Euler angles from ``entry(r, c)``, the matrix entries all times the same ``scale > 0``."""
    s = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for cyclic orders (XYZ, YZX, ZXY)
    m_ik, m_jk, m_kk = entry(i, k), entry(j, k), entry(k, k)
    m_ji, m_jj, m_ki, m_kj = entry(j, i), entry(j, j), entry(k, i), entry(k, j)
    # cos(b) from the two entries it scales keeps b accurate near +-90 degrees (arcsin does not);
    # (m_kk, -s m_jk) = cos(b) (cos a, sin a)
    x, y = m_kk, (-s) * m_jk
    cos_b = np.sqrt(x * x + y * y)
    b = np.arctan2(s * m_ik, cos_b)
    r = cos_b
    locked = cos_b < _GIMBAL_EPS * scale
    if np.any(locked):
        # R = R_i(a) R_j(b) R_k(c) with c := 0; R_j(b) fixes e_j, so R e_j = R_i(a) e_j, and
        # R_i(a) e_j = cos(a) e_j + s sin(a) e_k.
        x = np.where(locked, m_jj, x)
        y = np.where(locked, s * m_kj, y)
        r = np.sqrt(x * x + y * y)
    a = np.arctan2(y, x)
    # c from row j of R_i(a)^T R = R_j(b) R_k(c), with the a actually chosen, so that the three
    # angles reproduce R even where a itself is poorly determined (next to gimbal lock)
    r = np.where(r > 0, r, 1.0)
    ca, sa = x / r, y / r
    if s < 0:
        c = np.arctan2(sa * m_ki - ca * m_ji, ca * m_jj - sa * m_kj)
    else:
        c = np.arctan2(ca * m_ji + sa * m_ki, ca * m_jj + sa * m_kj)
    out = np.empty(np.shape(b) + (3,))
    out[..., 0] = a
    out[..., 1] = b
    out[..., 2] = c
    return out


def unwrap_euler(angles: np.ndarray, axis: int = 0) -> np.ndarray:
    """Remove 360-degree jumps along ``axis`` (time) of Euler angles ``(T, ..., 3)``."""
    if angles.shape[axis] < 2:
        return angles
    return np.unwrap(angles, axis=axis)


def continuous_euler(angles: np.ndarray, axis: int = 0, previous: np.ndarray | None = None) -> np.ndarray:
    """Euler angles ``(T, ..., 3)`` made continuous along ``axis`` (time), same rotations.

    Every rotation has two Euler solutions, ``(a, b, c)`` and ``(a + pi, pi - b, c + pi)`` (for
    every order), each up to whole turns per angle. The first frame keeps the given solution; each
    later frame takes the solution and the whole turns nearest to its predecessor, so a spin about
    any of the three axes comes out as a smooth ramp (the middle angle leaves [-pi/2, pi/2] when
    that is what continuity needs). ``previous`` (``(..., 3)``, already continuous) is the frame
    before the first one, to continue a sequence that is converted in pieces; the first frame is
    then chosen relative to it too. Returns a new array.

    Vectorised: ``distance(alt_t, alt_t-1) == distance(x_t, x_t-1)`` and ``distance(alt_t, x_t-1)
    == distance(x_t, alt_t-1)`` (angle differences taken modulo whole turns; only the sign of the
    middle difference changes), so "switch branch here" is a property of each pair of neighbouring
    frames alone and the branch is a running parity, as in ``make_continuous``.
    """
    x = np.moveaxis(np.asarray(angles, dtype=np.float64), axis, 0)
    if previous is not None:
        x = np.concatenate([np.asarray(previous, dtype=np.float64)[None], x], axis=0)
    else:
        x = x.copy()
    if x.shape[0] >= 2:
        delta = x[1:] - x[:-1]
        d_same = _wrap(delta)
        d_cross = delta + np.pi
        d_cross[..., 1] = np.pi - (x[1:, ..., 1] + x[:-1, ..., 1])
        d_cross = _wrap(d_cross)
        switch = np.einsum("...i,...i->...", d_cross, d_cross) < \
            np.einsum("...i,...i->...", d_same, d_same) - 1e-12
        if switch.any():
            flip = np.zeros(x.shape[:-1], dtype=bool)
            flip[1:] = (np.cumsum(switch, axis=0) & 1).astype(bool)
            x[flip] = x[flip] * (1.0, -1.0, 1.0) + (np.pi, np.pi, np.pi)
            delta = x[1:] - x[:-1]
        # whole turns, like np.unwrap but counted as integers so that no rounding accumulates
        turns = np.rint(delta * (0.5 / np.pi))
        if turns.any():
            x[1:] -= (2.0 * np.pi) * np.cumsum(turns, axis=0)
    if previous is not None:
        x = x[1:]
    return np.moveaxis(x, 0, axis)


def _wrap(x: np.ndarray) -> np.ndarray:
    """Angles minus the nearest whole turn: in [-pi, pi]."""
    return x - (2.0 * np.pi) * np.rint(x * (0.5 / np.pi))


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
