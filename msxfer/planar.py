"""Quaternions stored component first, ``(4, ...)``: one contiguous plane per component.

The retargeting's and the forward kinematics' products run on whole joints times whole clips; ``msxfer.rotations`` reads each
component as a view with a stride of four, which numpy loops over several times slower than over
a contiguous plane. Here every function does the arithmetic of its ``msxfer.rotations`` namesake,
term for term and in the same order (the same bits), on planes; ``planar`` and ``interleaved``
convert between the two layouts.
"""
from __future__ import annotations

import numpy as np

from . import rotations as rot


def planar(q: np.ndarray) -> np.ndarray:
    """``(4, ...)`` contiguous from quaternions ``q (..., 4)``."""
    return np.ascontiguousarray(np.moveaxis(q, -1, 0))


def interleaved(p: np.ndarray) -> np.ndarray:
    """``(..., 4)`` contiguous from planar quaternions ``p (4, ...)``."""
    return np.ascontiguousarray(np.moveaxis(p, 0, -1))


# the Hamilton product's terms per component, in ``rotations.multiply``'s order: (i, j, sign) for
# sign * a_i * b_j (the first term's sign is +)
_TERMS = (((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, -1)), ((0, 1, 1), (1, 0, 1), (2, 3, 1), (3, 2, -1)),
          ((0, 2, 1), (1, 3, -1), (2, 0, 1), (3, 1, 1)), ((0, 3, 1), (1, 2, 1), (2, 1, -1), (3, 0, 1)))


def pick(p: np.ndarray, joints) -> np.ndarray:
    """``p[:, joints]`` of a planar ``(4, J, ...)`` array, laid out plane by plane (fancy indexing
    would put the joint axis outermost in memory, and the products on its planes run slower)."""
    return np.take(p, joints, axis=1)


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of broadcastable planar ``(4, ...)`` arrays (``rotations.multiply``:
    each component's products summed left to right, here into its plane of the result)."""
    shape = a.shape[1:] if a.shape == b.shape else np.broadcast_shapes(a.shape[1:], b.shape[1:])
    out = np.empty((4,) + shape, dtype=np.result_type(a, b))
    term = np.empty(shape, dtype=out.dtype)
    a, b = _planes(a, shape), _planes(b, shape)
    for plane, ((i, j, _), *rest) in zip(out, _TERMS):
        np.multiply(a[i], b[j], out=plane)
        for i, j, sign in rest:
            np.multiply(a[i], b[j], out=term)
            (np.add if sign > 0 else np.subtract)(plane, term, out=plane)
    return out


def _planes(q: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """The four planes of ``q (4, ...)`` as operands of a product of shape ``shape``: one
    quaternion as it is, but one per joint (``(4, n, 1)``) spread over the frames, as numpy
    multiplies whole planes faster than it repeats a value along each row."""
    if q.shape[1:] != shape and q[0].size > 1:
        q = np.ascontiguousarray(np.broadcast_to(q, (4,) + shape))
    return tuple(q)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v (3, ...)`` rotated by planar unit quaternions ``q (4, ...)`` (``rotations.rotate``:
    ``v + w t + u x t``, ``t = 2 u x v``, term for term)."""
    w, x, y, z = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    out = np.empty((3,) + np.broadcast_shapes(q.shape[1:], v.shape[1:]), dtype=np.result_type(q, v))
    out[0] = vx + w * tx + (y * tz - z * ty)
    out[1] = vy + w * ty + (z * tx - x * tz)
    out[2] = vz + w * tz + (x * ty - y * tx)
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of planar unit quaternions ``(4, ...)`` (``rotations.conjugate``: x * -1 is -x)."""
    out = np.empty_like(q)
    out[0] = q[0]
    np.negative(q[1:], out=out[1:])
    return out


def normalize(q: np.ndarray) -> np.ndarray:
    """Planar unit quaternions ``(4, ...)``; a zero quaternion becomes the identity
    (``rotations.normalize``: its sum of squares runs over the components in order, as here)."""
    w, x, y, z = q
    n = np.sqrt(w * w + x * x + y * y + z * z)
    if np.all(n > 1e-12):  # then ``np.maximum(n, 1e-12)`` is ``n`` and nothing is replaced
        return q / n
    ident = np.zeros_like(q)
    ident[0] = 1.0
    return np.where(n > 1e-12, q / np.maximum(n, 1e-12), ident)


def slerp(q0: np.ndarray, q1: np.ndarray, t: float) -> np.ndarray:
    """``rotations.slerp`` of planar ``(4, ...)`` arrays at one ``t`` (a chain's few rows: in
    the other layout, by ``rotations.slerp`` itself)."""
    return planar(rot.slerp(interleaved(q0), interleaved(q1), np.full(q0.shape[1:], t)))


# the matrices of the products by a quaternion q on the left and on the right: entry (i, j) is
# sign * q[index], the coefficient of p_j in component i of q * p (or p * q)
_INDEX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_LEFT = np.array([[1, -1, -1, -1], [1, 1, -1, 1], [1, 1, 1, -1], [1, -1, 1, 1]], dtype=float)
_RIGHT = np.array([[1, -1, -1, -1], [1, 1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1]], dtype=float)


def left_matrices(q: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)``: the matrices of ``p -> q * p`` for quaternions ``q (..., 4)`` (interleaved),
    so that a constant product over a clip is one matrix product (``transform``)."""
    return np.asarray(q, dtype=float)[..., _INDEX] * _LEFT


def right_matrices(q: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)``: the matrices of ``p -> p * q`` for quaternions ``q (..., 4)`` (interleaved)."""
    return np.asarray(q, dtype=float)[..., _INDEX] * _RIGHT


def transform(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Planar ``(4, n, T)``: per joint ``k`` the matrix ``m[k] (4, 4)`` times each frame's quaternion
    of ``p (4, n, T)``: a chain of constant products (``left_matrices``, ``right_matrices``) on a
    whole clip in one pass (a tenth of their cost as ``multiply``s; the bits are those of a sum of
    four products, not of each product in turn). Laid out joint by joint (each plane's rows a
    frame apart), as the matrix product leaves it."""
    return np.matmul(m, p.transpose(1, 0, 2)).transpose(1, 0, 2)
