"""Motion <-> network features, resampling, and the normaliser.

Features of a motion at the model's frame rate (see DESIGN.md):

- ``x (C, T)``, C = 4 J: every joint's local rotation quaternion, with the heading (yaw about +Y)
  of the trajectory joint removed, made sign-continuous over time, flattened joint-major.
- ``r (4, T)``: the trajectory control signal: planar velocity of the trajectory joint in its own
  heading frame (x, z; file units per model frame), its height, and its yaw rate (radians/frame).

The trajectory joint is the pelvis (see ``trajectory_joint``); its world position and heading are
the character's trajectory.
Heading and root position are not features the network may change: transfer puts the content's
back, so a walk going north and one going east look the same to the network.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rotations as rot
from .motion import Motion, Skeleton

COND_CHANNELS = 4
_STD_FLOOR = 1e-4


def trajectory_joint(skeleton: Skeleton) -> int:
    """Index of the joint whose world position and heading are the character's trajectory.

    The pelvis: the first joint, going down from the root, with more than one child. That is the
    root itself on most skeletons, and ``Hips`` under Bandai-Namco's ``joint_Root``. It depends on
    the hierarchy only, so every clip of a skeleton agrees.
    """
    j = 0
    while True:
        children = [k for k, p in enumerate(skeleton.parents) if p == j]
        if len(children) != 1:
            return j
        j = children[0]


def _ancestors_world(rotations: np.ndarray, parents: np.ndarray, j: int) -> np.ndarray:
    """World rotation ``(T, 4)`` of the parent of joint ``j`` (identity for the root)."""
    chain = []
    p = parents[j]
    while p >= 0:
        chain.append(p)
        p = parents[p]
    q = np.zeros(rotations.shape[:1] + (4,))
    q[:, 0] = 1.0
    for a in reversed(chain):
        q = rot.multiply(q, rotations[:, a])
    return q


def remove_heading(rotations: np.ndarray, parents: np.ndarray, tj: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(T, J, 4)`` with the heading of joint ``tj`` removed, and that heading ``(T, 4)``."""
    parent = _ancestors_world(rotations, parents, tj)
    world = rot.multiply(parent, rotations[:, tj])
    h = rot.heading(world)
    out = rotations.copy()
    # world' = h^-1 world  =>  local' = parent^-1 h^-1 parent local
    out[:, tj] = rot.multiply(rot.conjugate(parent), rot.multiply(rot.conjugate(h), world))
    return out, h


def apply_heading(rotations: np.ndarray, parents: np.ndarray, tj: int, h: np.ndarray) -> np.ndarray:
    """Inverse of ``remove_heading``: put heading ``h (T, 4)`` back on joint ``tj``."""
    parent = _ancestors_world(rotations, parents, tj)
    out = rotations.copy()
    world = rot.multiply(h, rot.multiply(parent, rotations[:, tj]))
    out[:, tj] = rot.multiply(rot.conjugate(parent), world)
    return out


def control_signal(motion: Motion, tj: int) -> np.ndarray:
    """Trajectory control signal ``r (4, T)`` of ``motion`` (see module docstring)."""
    _, world_pos, world_rot = _trajectory(motion, tj)
    t = motion.n_frames
    h = rot.heading(world_rot)
    yaw = np.unwrap(rot.yaw_angle(world_rot)) if t else np.zeros(0)
    vel = np.zeros((t, 3))
    yaw_rate = np.zeros(t)
    if t > 1:
        vel[:-1] = world_pos[1:] - world_pos[:-1]
        vel[-1] = vel[-2]
        yaw_rate[:-1] = yaw[1:] - yaw[:-1]
        yaw_rate[-1] = yaw_rate[-2]
    local_vel = rot.rotate(rot.conjugate(h), vel)
    return np.stack([local_vel[:, 0], local_vel[:, 2], world_pos[:, 1], yaw_rate], axis=0)


def _trajectory(motion: Motion, tj: int):
    parent = _ancestors_world(motion.rotations, motion.skeleton.parents, tj)
    chain_pos = _world_translation(motion, tj)
    world_rot = rot.multiply(parent, motion.rotations[:, tj])
    return parent, chain_pos, world_rot


def _world_translation(motion: Motion, j: int) -> np.ndarray:
    parents = motion.skeleton.parents
    chain = [j]
    while parents[chain[-1]] >= 0:
        chain.append(parents[chain[-1]])
    pos = np.zeros((motion.n_frames, 3))
    q = np.zeros((motion.n_frames, 4))
    q[:, 0] = 1.0
    for a in reversed(chain):
        pos = pos + rot.rotate(q, motion.translations[:, a])
        q = rot.multiply(q, motion.rotations[:, a])
    return pos


def ancestors_of(parents: np.ndarray, j: int) -> list[int]:
    """Indices of the ancestors of joint ``j``, nearest first."""
    out, p = [], parents[j]
    while p >= 0:
        out.append(int(p))
        p = parents[p]
    return out


def fold_ancestors(rotations: np.ndarray, parents: np.ndarray, tj: int) -> np.ndarray:
    """Rotations ``(T, J, 4)`` with the ancestors of ``tj`` set to the identity and ``tj`` holding its
    world rotation: every joint's world rotation is unchanged."""
    out = rotations.copy()
    out[:, tj] = rot.multiply(_ancestors_world(rotations, parents, tj), rotations[:, tj])
    out[:, ancestors_of(parents, tj)] = np.array([1.0, 0.0, 0.0, 0.0])
    return out


def motion_to_features(motion: Motion, tj: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features ``x (4J, T)``, control ``r (4, T)`` and the removed heading ``h (T, 4)``.

    The ancestors of the trajectory joint are folded into it, so a take turned at a joint above
    the pelvis (Bandai's ``joint_Root``) has the same features as one turned at the pelvis.
    """
    parents = motion.skeleton.parents
    local, h = remove_heading(motion.rotations, parents, tj)
    local = fold_ancestors(local, parents, tj)
    local = rot.make_continuous(local * np.where(local[:1, :, :1] < 0, -1.0, 1.0), axis=0)
    x = local.reshape(motion.n_frames, -1).T
    return x, control_signal(motion, tj), h


def features_to_rotations(x: np.ndarray, parents: np.ndarray, tj: int, h: np.ndarray,
                          ancestors: np.ndarray | None = None) -> np.ndarray:
    """Rotations ``(T, J, 4)`` from features ``x (4J, T)`` and heading ``h (T, 4)``.

    ``ancestors (T, J, 4)``: rotations to take the trajectory joint's ancestors from (the content's
    own; they are not features); identity when None.
    """
    q = rot.normalize(np.ascontiguousarray(x.T).reshape(x.shape[1], -1, 4))
    up = ancestors_of(parents, tj)
    q[:, up] = np.array([1.0, 0.0, 0.0, 0.0])
    q = apply_heading(q, parents, tj, h)  # q[:, tj] is now the trajectory joint's world rotation
    if ancestors is not None and up:
        q[:, up] = ancestors[:, up]
        q[:, tj] = rot.multiply(rot.conjugate(_ancestors_world(q, parents, tj)), q[:, tj])
    return q


def resample(motion: Motion, fps: float) -> Motion:
    """``motion`` resampled to ``fps`` over its own duration (slerp rotations, lerp translations)."""
    if motion.n_frames == 0:
        times = np.zeros(0)
    elif abs(motion.frame_time * fps - 1.0) < 1e-4:
        # the same rate written with few digits (0.0333333 s for 30 fps): every frame, however long
        times = np.arange(motion.n_frames) * motion.frame_time
    else:
        # a thousandth of a model frame of slack for a last frame that falls on the grid
        times = np.arange(0.0, (motion.n_frames - 1) * motion.frame_time + 1e-3 / fps, 1.0 / fps)
    rots, trans = sample_at(motion, times)
    return Motion(motion.skeleton, rots, trans, 1.0 / fps, None)


def sample_at(motion: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations ``(N, J, 4)`` and translations ``(N, J, 3)`` of ``motion`` at ``times (N,)`` seconds."""
    return sample_arrays(motion.rotations, motion.translations, motion.frame_time, times)


def sample_arrays(rotations: np.ndarray, translations: np.ndarray, frame_time: float,
                  times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate ``rotations (T, J, 4)`` (slerp) and ``translations (T, J, 3)`` (lerp) at ``times``."""
    i0, i1, w = _neighbours(rotations.shape[0], frame_time, times)
    rots = rot.slerp(rotations[i0], rotations[i1], np.broadcast_to(w, (len(w), rotations.shape[1])))
    trans = translations[i0] * (1 - w[..., None]) + translations[i1] * w[..., None]
    return rots, trans


def sample_rotations(rotations: np.ndarray, frame_time: float, times: np.ndarray) -> np.ndarray:
    """``sample_arrays``' rotations alone: ``rotations (T, J, 4)`` slerped at ``times (N,)``."""
    i0, i1, w = _neighbours(rotations.shape[0], frame_time, times)
    return rot.slerp(rotations[i0], rotations[i1], np.broadcast_to(w, (len(w), rotations.shape[1])))


def _neighbours(t: int, frame_time: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frames before and after each time ``(N,)``, (N,), and the weight of the later one ``(N, 1)``."""
    f = np.clip(np.asarray(times, dtype=float) / frame_time, 0.0, max(t - 1, 0))
    i0 = np.minimum(np.floor(f).astype(np.int64), max(t - 2, 0))
    i1 = np.minimum(i0 + 1, t - 1)
    return i0, i1, (f - i0)[:, None]


@dataclass
class Normaliser:
    """Per-channel standardisation; channels that never move keep scale 1 (no NaN, no blow-up)."""

    mean: np.ndarray  # (C,)
    std: np.ndarray  # (C,)

    @classmethod
    def fit(cls, data: np.ndarray) -> "Normaliser":
        """Fit on ``data (N, C, T)``."""
        mean = data.mean(axis=(0, 2))
        std = data.std(axis=(0, 2))
        std = np.where(std < _STD_FLOOR, 1.0, std)
        return cls(mean.astype(np.float64), std.astype(np.float64))

    def transform(self, x: np.ndarray) -> np.ndarray:
        """``x (..., C, T)`` -> normalised."""
        return (x - self.mean[:, None]) / self.std[:, None]

    def inverse(self, y: np.ndarray) -> np.ndarray:
        return y * self.std[:, None] + self.mean[:, None]

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Normaliser":
        return cls(np.asarray(d["mean"], dtype=np.float64), np.asarray(d["std"], dtype=np.float64))
