"""Skeleton and Motion: plain arrays with documented shapes.

Quaternions follow the convention of ``msxfer.rotations`` (w, x, y, z; +Y up).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from . import planar as pq
from . import rotations as rot

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class Skeleton:
    """A joint hierarchy.

    names: joint names, parents before children; parents (J,) int, -1 for the root;
    offsets (J, 3) rest translations in file units; channels: per joint the BVH channel names in
    file order (canonical spelling, e.g. ``("Xposition", ..., "Zrotation")``).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def rotation_order(self, j: int) -> str | None:
        """Euler order of joint ``j`` (e.g. "ZXY") or None when it has no rotation channels."""
        order = "".join(c[0] for c in self.channels[j] if c in ROTATION_CHANNELS)
        return order or None

    def index(self, name: str) -> int:
        return self.names.index(name)

    def same_topology(self, other: "Skeleton") -> bool:
        """Same joint names and parents (bone lengths may differ)."""
        return self.names == other.names and np.array_equal(self.parents, other.parents)

    def bone_lengths(self) -> np.ndarray:
        """Length of each joint's offset ``(J,)``."""
        return np.linalg.norm(self.offsets, axis=-1)


@dataclass
class Motion:
    """An animated skeleton.

    rotations (T, J, 4): local joint rotations, unit quaternions;
    translations (T, J, 3): local joint translations (the offset, or the position channels where a
    joint has them; ``translations[:, 0]`` is the root position); frame_time: seconds per frame.
    ``source`` carries what is needed to write the file back with its own header (see ``bvh``).
    """

    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    frame_time: float
    source: object | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def root_positions(self) -> np.ndarray:
        """``(T, 3)`` root translation."""
        return self.translations[:, 0]

    def copy(self, **changes) -> "Motion":
        """A copy with some fields replaced (arrays are copied unless replaced)."""
        base = {k: getattr(self, k).copy() for k in ("rotations", "translations") if k not in changes}
        return replace(self, **base, **changes)


class JointTracks:
    """World rotations ``(T, n, 4)`` or positions ``(T, n, 3)`` of some joints, indexed by joint id as the
    full ``(T, J, .)`` array would be: ``tracks[:, j]``, ``tracks[f, j]``, ``tracks[:, [j, k]]``, and
    ``tracks[f]`` (the same joints on frames ``f``). Only the joints computed are stored (a leg's
    chain is a third of a body), so a 10-minute take's foot lock does not fill gigabytes."""

    def __init__(self, data: np.ndarray, column: np.ndarray) -> None:
        self.data, self.column = data, column  # column (J,): where joint j is in data, -1 if absent

    def __getitem__(self, key):
        if not isinstance(key, tuple):
            return JointTracks(self.data[key], self.column)
        frames, joints = key
        col = self.column[joints]
        if (col < 0 if isinstance(joints, (int, np.integer)) else (col < 0).any()):
            raise IndexError(f"joint {joints} was not computed")
        return self.data[frames, col]


FK_BLOCK = 32768  # joint-frames (frames x joints, all motions together) per step of ``chain_kinematics``: the
# planes stay in cache (measured: two 5806-frame legs 11 ms a pass in steps of 4096 frames, 17 ms in one), a long
# take needs no temporaries of its length, and every row gets the same bits


def chain_kinematics(motion: Motion, joints, rotations: bool = True) -> tuple[JointTracks | None, JointTracks]:
    """World rotations and positions of ``joints`` (indices) and their ancestors only, stored compactly.

    Computed ``FK_BLOCK`` joint-frames at a time (every product is per frame, so the bits are those
    of one pass), so a 10-minute take needs no temporaries of its full length. ``rotations=False`` keeps
    only the positions (the rotations come back as None)."""
    return chain_kinematics_many([motion], joints, [rotations])[0]


def chain_kinematics_many(motions: list[Motion], joints, rotations: list[bool] | None = None
                          ) -> list[tuple[JointTracks | None, JointTracks]]:
    """``chain_kinematics`` of motions with one hierarchy and one frame count, their frames side by
    side in one pass (a short clip's numpy calls once, not once per motion; each row's products are
    its own, so the bits are those of one call per motion). ``rotations``: per motion, whether to
    keep its world rotations (default all)."""
    sk, k = motions[0].skeleton, len(motions)
    keep = [True] * k if rotations is None else list(rotations)
    need = np.zeros(sk.n_joints, dtype=bool)
    for j in joints:
        while j >= 0 and not need[j]:
            need[j] = True
            j = sk.parents[j]
    column = np.full(sk.n_joints, -1)
    column[need] = np.arange(int(need.sum()))
    t, n = motions[0].n_frames, int(need.sum())
    joint_of = np.flatnonzero(need)  # the joint in each column
    steps = [(column[js], sk.parents[js]) for js in (level[need[level]] for level in
                                                   _levels(tuple(int(p) for p in sk.parents))) if len(js)]
    step = max(1, FK_BLOCK // (k * n))
    world_pos = [np.empty((t, n, 3)) for _ in motions]
    world_rot = [np.empty((t, n, 4)) if kept else None for kept in keep]
    for a in range(0, t, step):
        b = min(t, a + step)
        wr, wp = _chain_block(motions, a, b, joint_of, steps, column)
        for i in range(k):  # motion i's frames [a, b) are columns [i (b - a), (i + 1) (b - a)) of the block
            world_pos[i][a:b] = wp[:, :, i * (b - a):(i + 1) * (b - a)].transpose(2, 1, 0)
            if keep[i]:
                world_rot[i][a:b] = wr[:, :, i * (b - a):(i + 1) * (b - a)].transpose(2, 1, 0)
    return [(None if r is None else JointTracks(r, column), JointTracks(p, column)) for r, p in zip(world_rot, world_pos)]


def _chain_block(motions: list[Motion], a: int, b: int, joint_of: np.ndarray, steps: list, column: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of frames ``[a, b)`` of the joints ``joint_of`` of each motion, side by side,
    level by level: planar world rotations ``(4, n, frames)`` and positions ``(3, n, frames)``.

    Computed on planar arrays (``msxfer.planar``: one contiguous plane per component, about twice
    as fast as the strided components of ``(..., 4)`` arrays), whose arithmetic is
    ``msxfer.rotations``' term for term: the same bits. Only the joints needed are gathered, each
    motion's straight into its place in the planes."""
    f, n = b - a, len(joint_of)
    q, v = np.empty((4, n, len(motions) * f)), np.empty((3, n, len(motions) * f))
    for i, m in enumerate(motions):
        q[:, :, i * f:(i + 1) * f] = m.rotations[a:b, joint_of].transpose(2, 1, 0)
        v[:, :, i * f:(i + 1) * f] = m.translations[a:b, joint_of].transpose(2, 1, 0)
    wr, wp = np.empty_like(q), np.empty_like(v)
    for cs, ps in steps:
        if ps[0] < 0:  # the roots (depth 0)
            wr[:, cs], wp[:, cs] = q[:, cs], v[:, cs]
            continue
        parent = pq.pick(wr, column[ps])
        wr[:, cs] = pq.multiply(parent, pq.pick(q, cs))
        wp[:, cs] = pq.pick(wp, column[ps]) + pq.rotate(parent, pq.pick(v, cs))
    return wr, wp


def forward_kinematics(motion: Motion, joints=None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``(T, J, 4)`` and world positions ``(T, J, 3)`` of every joint, or with
    ``joints`` (indices) of those and their ancestors only (the other entries are NaN).

    One vectorised step per depth of the hierarchy rather than per joint: the same products as a
    walk joint by joint (so the same bits), with a tenth of the numpy calls on a mocap skeleton.
    ``chain_kinematics`` gives the same numbers for some joints without the full arrays."""
    sk = motion.skeleton
    wr, wp = chain_kinematics(motion, range(sk.n_joints) if joints is None else joints)
    if joints is None:
        return wr.data, wp.data  # every joint, in order (parents come before children)
    have = np.flatnonzero(wr.column >= 0)
    world_rot = np.full((motion.n_frames, sk.n_joints, 4), np.nan)
    world_pos = np.full((motion.n_frames, sk.n_joints, 3), np.nan)
    world_rot[:, have], world_pos[:, have] = wr.data, wp.data
    return world_rot, world_pos


@functools.lru_cache(maxsize=64)
def _levels(parents: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """Joint indices by depth in the hierarchy (parents come before children in a BVH file)."""
    depth = np.zeros(len(parents), dtype=int)
    for j, p in enumerate(parents):
        depth[j] = depth[p] + 1 if p >= 0 else 0
    return tuple(np.flatnonzero(depth == d) for d in range(int(depth.max(initial=0)) + 1))


def world_positions(motion: Motion) -> np.ndarray:
    """World positions ``(T, J, 3)`` of every joint."""
    return forward_kinematics(motion)[1]


def skeleton_height(skeleton: Skeleton) -> float:
    """Height of the rest pose (offsets, no rotation), in file units: the body's size."""
    offsets = np.ascontiguousarray(skeleton.offsets, dtype=float)
    parents = np.ascontiguousarray(skeleton.parents, dtype=np.int64)
    # every transfer asks for it (the foot lock's scale), mostly of the same skeleton
    return _rest_height(offsets.tobytes(), parents.tobytes(), len(parents))


@functools.lru_cache(maxsize=256)
def _rest_height(offsets: bytes, parents: bytes, n: int) -> float:
    off = np.frombuffer(offsets).reshape(n, 3)
    par = np.frombuffer(parents, dtype=np.int64)
    sk = Skeleton(tuple(str(j) for j in range(n)), par, off, tuple(() for _ in range(n)))
    rest = Motion(sk, np.tile([1.0, 0.0, 0.0, 0.0], (1, n, 1)), off[None].copy(), 1.0)
    y = world_positions(rest)[0, :, 1]
    height = float(y.max() - y.min())
    return height if height > 0 else float(np.linalg.norm(off, axis=-1).sum()) or 1.0


def local_positions(motion: Motion) -> np.ndarray:
    """Root-local joint positions ``(T, J, 3)``: root x/z removed, heading turned to face +Z."""
    pos = world_positions(motion)
    root = motion.translations[:, 0].copy()
    root[:, 1] = 0.0
    inv_heading = rot.conjugate(rot.heading(motion.rotations[:, 0]))
    return rot.rotate(inv_heading[:, None], pos - root[:, None])
