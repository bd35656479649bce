"""Two-bone leg IK and the foot turn of the foot lock (``msxfer.footlock``), on rows of frames.

Every function here works frame by frame (row by row), so rows of several legs, or of a leg's
frames in blocks, can be solved in one call: each row gets the bits it would get alone.
"""
from __future__ import annotations

import numpy as np

from . import rotations as rot

_TINY = 1e-9


def knee_hinge(knee_rotations: np.ndarray, min_bend: float = np.radians(15.0)) -> np.ndarray | None:
    """The knee's hinge axis ``(3,)`` in its parent's (the hip's) frame: the mean axis of its local
    rotations ``(N, 4)``, weighted by how far each bends; None if none bends ``min_bend`` radians
    (a nearly straight knee's rotations are about any axis, so they do not tell its hinge)."""
    q = knee_rotations * np.where(knee_rotations[:, :1] < 0, -1.0, 1.0)  # the short way round
    sin_half = rot.norm(q[:, 1:])
    if not len(q) or sin_half.max() < np.sin(min_bend / 2):
        return None
    v = q[:, 1:].sum(axis=0)  # sum of sin(angle / 2) * axis
    return v / np.linalg.norm(v)


def two_bone_ik(world_rot: np.ndarray, world_pos: np.ndarray, parents: np.ndarray, leg,
                target: np.ndarray, hinge: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """New local rotations ``(N, 4)`` of the hip, knee and ankle that put the ankle at ``target (N, 3)``.

    ``world_rot (N, J, 4)`` and ``world_pos (N, J, 3)`` are the pose's forward kinematics (arrays, or
    ``motion.JointTracks`` of the leg's chain); ``leg`` a ``footlock.legs.Leg``; ``hinge (3,)`` is the
    knee's axis in the hip's frame (``knee_hinge``). The knee turns about its hinge only (whatever
    twist it had stays) by the least angle that gives the hip-ankle distance the target needs; then
    the hip swings the leg, by the shortest arc, to point at the target. The ankle keeps its world
    rotation. A target out of reach gets the knee as far as it goes and the leg pointed at it. Also
    returns which frames were out of reach ``(N,)``.
    """
    return solve_legs(world_pos[:, leg.hip], world_pos[:, leg.knee], world_pos[:, leg.ankle],
                      world_rot[:, parents[leg.hip]], world_rot[:, leg.hip], world_rot[:, leg.knee],
                      world_rot[:, leg.ankle], target, hinge)


def solve_legs(ph: np.ndarray, pk: np.ndarray, pa: np.ndarray, above: np.ndarray, hip_world: np.ndarray,
               knee_world: np.ndarray, ankle_world: np.ndarray, target: np.ndarray, hinge: np.ndarray
               ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """``two_bone_ik`` on rows: world positions ``(N, 3)`` of hips, knees and ankles, world rotations
    ``(N, 4)`` of the hips' parents, hips, knees and ankles, targets ``(N, 3)`` and hinges ``(3,)`` or
    ``(N, 3)`` (a row per leg and frame, legs mixed freely)."""
    h, k, sh, s_perp, a, b, c = _knee_terms(ph, pk, pa, hip_world, hinge)
    r = np.hypot(b, c)
    d = rot.norm(target - ph)
    want = (0.5 * (d * d - np.sum(k * k, axis=-1) - np.sum(sh * sh, axis=-1)) - a) / np.maximum(r, _TINY)
    unreachable = np.abs(want) > 1.0
    phi = np.arctan2(c, b)
    turn = np.arccos(np.clip(want, -1.0, 1.0))
    # of the two knee angles that give that distance, the one bent the hinge's own way (the turn ``phi``
    # straightens the leg, ``turn`` past it bends it forward): choosing the nearer of the two instead
    # flips a nearly straight or overstretched knee backwards and forwards from frame to frame
    bend = np.where(r > _TINY, _wrap(phi + turn), 0.0)
    d_knee = rot.from_axis_angle(h, bend)  # in the world, about the knee
    new_ankle = pk + rot.rotate(d_knee, sh)
    d_hip = _arc(_unit(new_ankle - ph, -k, _TINY), _unit(target - ph, new_ankle - ph, _TINY), h)
    hip_new = rot.multiply(d_hip, hip_world)
    knee_new = rot.multiply(d_hip, rot.multiply(d_knee, knee_world))
    local = (rot.multiply(rot.conjugate(above), hip_new),
             rot.multiply(rot.conjugate(hip_new), knee_new),
             rot.multiply(rot.conjugate(knee_new), ankle_world))
    return tuple(rot.normalize(q) for q in local), unreachable


def _knee_terms(ph, pk, pa, hip_world, hinge):
    """The hinge in the world ``h``, thigh ``k`` and shin ``sh`` (and its part across the hinge), and
    ``a, b, c`` with ``|k + R(h, t) sh|^2 = |k|^2 + |sh|^2 + 2 (a + b cos t + c sin t)``: the
    hip-ankle distance as the knee turns by ``t`` about its hinge."""
    h = rot.rotate(hip_world, np.broadcast_to(hinge, ph.shape))  # the hinge in the world, per frame
    k, sh = pk - ph, pa - pk
    s_par = np.sum(sh * h, axis=-1, keepdims=True) * h
    s_perp = sh - s_par
    a = np.sum(k * s_par, axis=-1)
    b = np.sum(k * s_perp, axis=-1)
    c = np.sum(k * rot.cross(h, s_perp), axis=-1)
    return h, k, sh, s_perp, a, b, c


def leg_reach(ph: np.ndarray, pk: np.ndarray, pa: np.ndarray, hip_world: np.ndarray, hinge: np.ndarray
              ) -> np.ndarray:
    """``(N,)`` the farthest the ankle can be from the hip (at ``ph (N, 3)``) with the knee turning
    about its hinge only: what ``solve_legs`` can reach (rows as there)."""
    _, k, sh, _, a, b, c = _knee_terms(ph, pk, pa, hip_world, hinge)
    return np.sqrt(np.maximum(np.sum(k * k, axis=-1) + np.sum(sh * sh, axis=-1) + 2.0 * (a + np.hypot(b, c)), 0.0))


def turn_feet(pa: np.ndarray, pt: np.ndarray, goal: np.ndarray, above_world: np.ndarray, ankle_world: np.ndarray,
              up: np.ndarray | None = None) -> np.ndarray:
    """New local ankle rotations ``(N, 4)`` that turn each foot (its ankle's world rotation, by the
    shortest arc about the ankle at ``pa (N, 3)``) so that its toe at ``pt`` points at ``goal``;
    ``above_world``: the world rotations of the ankle's parent (the knee, or a twist joint below it)."""
    now = _unit(pt - pa, np.broadcast_to([0.0, 0.0, 1.0], pt.shape), _TINY)
    side = _unit(rot.cross(now, [0.0, 1.0, 0.0] if up is None else up), np.broadcast_to([1.0, 0.0, 0.0], now.shape),
                 _TINY)
    turn = _arc(now, _unit(goal - pa, now, _TINY), side)
    return rot.normalize(rot.multiply(rot.conjugate(above_world), rot.multiply(turn, ankle_world)))


def _wrap(t: np.ndarray) -> np.ndarray:
    return (t + np.pi) % (2.0 * np.pi) - np.pi


def _unit(x: np.ndarray, fallback: np.ndarray, eps: float) -> np.ndarray:
    """``x (N, 3)`` normalised; rows not longer than ``eps`` take ``fallback`` normalised, or -Y."""
    out = np.tile([0.0, -1.0, 0.0], (len(x), 1))
    for c in (fallback, x):
        n = rot.norm(c)
        ok = n > eps
        out[ok] = c[ok] / n[ok, None]
    return out


def _arc(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Shortest rotations ``(N, 4)`` taking unit ``a`` to unit ``b``; a half turn about ``axis``
    where they are opposite."""
    q = np.concatenate([1.0 + np.sum(a * b, axis=-1, keepdims=True), rot.cross(a, b)], axis=-1)
    flat = rot.norm(q) < 1e-12
    q[flat] = np.concatenate([np.zeros((int(flat.sum()), 1)), axis[flat]], axis=-1)
    return rot.normalize(q)
