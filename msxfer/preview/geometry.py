"""The geometry of a preview: which joints are drawn and on which side, and the camera.

Sides come from joint names (``limb_side``, ``joint_sides``); a ground marker at the root, above the
hips (Bandai-Namco's ``joint_Root``), is not drawn (``body_joints``). The camera is a fixed oblique
orthographic view (``view_matrix``: turned ``AZIMUTH`` degrees about +Y, raised ``ELEVATION``
degrees) that either follows the character's trajectory joint and heading, smoothed over
``SMOOTH_S`` seconds (``follow_camera``), or stays put (``scene.Scene`` frames the whole clip then).
"""
from __future__ import annotations

import math
import re
from typing import Sequence

import numpy as np

from .. import rotations as rot
from ..features import trajectory_joint
from ..motion import Motion

AZIMUTH = 35.0  # degrees the camera is turned about +Y from straight in front of the character
ELEVATION = 18.0  # degrees the camera looks down
SMOOTH_S = 0.4  # seconds of smoothing of the followed trajectory (position and heading)

_BODY_WORDS = ("hip", "knee", "ankle", "foot", "toe", "thigh", "shin", "leg", "upleg", "buttock", "collar",
               "clavicle", "shoulder", "shldr", "arm", "uparm", "forearm", "elbow", "wrist", "hand", "thumb",
               "finger", "index", "middle", "ring", "pinky", "heel", "knuckle")
_CAMEL = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|[0-9]+")


def limb_side(name: str) -> int:
    """+1 for a left-side joint name, -1 for a right-side one, 0 when the name says neither."""
    words = []
    for part in re.split(r"[^A-Za-z0-9]+", name):
        words += _CAMEL.findall(part)
    side = 0
    for w in words:
        low = w.lower()
        s = 0
        if low in ("left", "l"):
            s = 1
        elif low in ("right", "r"):
            s = -1
        elif len(low) > 1 and low[0] in "lr" and low[1:].rstrip("0123456789") in _BODY_WORDS:
            s = 1 if low[0] == "l" else -1  # lhip, rthumb, lelbow (lowercase run-together names)
        if s:
            if side and s != side:
                return 0
            side = s
    return side


def view_matrix() -> np.ndarray:
    """Camera-frame -> view rows (u right, v up, w towards the viewer): turn, then look down."""
    a, e = math.radians(AZIMUTH), math.radians(ELEVATION)
    ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    rx = np.array([[1, 0, 0], [0, math.cos(e), -math.sin(e)], [0, math.sin(e), math.cos(e)]])
    return rx @ ry


def follow_camera(m: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed trajectory-joint position ``(N, 3)`` and heading yaw ``(N,)`` at ``times``."""
    tj = trajectory_joint(m.skeleton)
    parents = m.skeleton.parents
    chain = [tj]
    while parents[chain[-1]] >= 0:
        chain.append(int(parents[chain[-1]]))
    t = m.n_frames
    pos = np.zeros((t, 3))
    q = np.zeros((t, 4))
    q[:, 0] = 1.0
    for a in reversed(chain):
        pos = pos + rot.rotate(q, m.translations[:, a])
        q = rot.multiply(q, m.rotations[:, a])
    yaw = _facing_yaw(m, tj, pos, q)
    win = max(1, int(round(SMOOTH_S / m.frame_time))) | 1  # odd: centred, no lag
    if win > 1 and t > 1:
        pos = np.stack([_smooth(pos[:, 0], win), pos[:, 1], _smooth(pos[:, 2], win)], -1)
        yaw = _smooth(yaw, win)
    f = np.clip(times / m.frame_time, 0, t - 1)
    grid = np.arange(t)
    return (np.stack([np.interp(f, grid, pos[:, i]) for i in range(3)], -1), np.interp(f, grid, yaw))


def _facing_yaw(m: Motion, tj: int, pos: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Unwrapped facing angle ``(T,)`` about +Y of the trajectory joint (0 = facing +Z).

    From the hips' left-to-right line where the trajectory joint has a left and a right child (the
    facing is then perpendicular to it, horizontal): unlike the swing-twist heading of the joint's
    rotation, that does not swing when the character bends over, and it does not depend on the
    joint's rest orientation (Bandai-Namco's hips carry a 90-degree one, so a bow reads as a
    50-degree turn). Frames where that line is close to vertical take the angle from their
    neighbours. Without a left/right pair: ``rotations.yaw_angle`` of the joint's rotation.
    """
    sk = m.skeleton
    kids = [j for j, p in enumerate(sk.parents) if p == tj]
    left = [j for j in kids if limb_side(sk.names[j]) > 0]
    right = [j for j in kids if limb_side(sk.names[j]) < 0]
    t = len(pos)
    if left and right:
        def child_pos(js):
            return pos + rot.rotate(q, m.translations[:, js].mean(axis=1))
        across = child_pos(left) - child_pos(right)
        horizontal = np.hypot(across[:, 0], across[:, 2])
        valid = horizontal > 0.3 * np.linalg.norm(across, axis=-1)
        if valid.any():
            # facing = across x up: (ax, 0, az) x (0, 1, 0) = (-az, 0, ax)
            ang = np.arctan2(-across[:, 2], across[:, 0])
            ang_v = np.unwrap(ang[valid]) if valid.sum() > 1 else ang[valid]
            return np.interp(np.arange(t), np.flatnonzero(valid), ang_v)
    yaw = rot.yaw_angle(q)
    return np.unwrap(yaw) if t > 1 else yaw


def _smooth(x: np.ndarray, win: int) -> np.ndarray:
    """Centred moving average (edges padded with the end values)."""
    half = win // 2
    pad = np.pad(x, (half, win - 1 - half), mode="edge")
    c = np.cumsum(np.concatenate([[0.0], pad]))
    return (c[win:] - c[:-win]) / win


def body_joints(sk) -> np.ndarray:
    """Joints to draw: all but the ancestors of the trajectory joint when that joint has position
    channels of its own (Bandai-Namco's ``joint_Root``: a ground marker, not a body part, joined to
    the hips by a "bone" that stretches as the character moves)."""
    tj = trajectory_joint(sk)
    hidden = set()
    if any(c.endswith("position") for c in sk.channels[tj]):
        p = sk.parents[tj]
        while p >= 0:
            hidden.add(int(p))
            p = sk.parents[p]
    return np.array([j for j in range(sk.n_joints) if j not in hidden], dtype=np.int64)


def joint_sides(names: Sequence[str], parents: np.ndarray) -> np.ndarray:
    """Side of every joint: its own name's, else its nearest sided ancestor's."""
    out = np.zeros(len(names), dtype=np.int64)
    for j, nm in enumerate(names):
        s = limb_side(nm)
        if s == 0 and parents[j] >= 0:
            s = out[parents[j]]
        out[j] = s
    return out
