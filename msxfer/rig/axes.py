"""Up axis, facing, body size and units of a skeleton, read from its rest pose and roles.

Up is the opposite of where the legs point at rest (hips to feet), snapped to the nearest file
axis; left is from the right thigh to the left one, snapped in the floor plane; forward is
``left x up`` (right-handed, as BVH is). A biped's spine points up too: a skeleton whose spine
lies along the floor (the elephant in ``wild/``, whose joints carry Biped names) is refused.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..motion import Motion, Skeleton, chain_kinematics, world_positions
from .roles import SIDES, HOW_TO_MAP, RigError, Roles

AXIS_NAMES = ("+X", "+Y", "+Z", "-X", "-Y", "-Z")
MAX_SPINE_TILT = 45.0  # degrees between the rest spine (hips to head) and up; a biped stands
# typical standing heights in metres, and the unit names they suggest
UNITS = (("m", 1.0), ("dm", 0.1), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254), ("CMU units", 0.0564))


@dataclass(frozen=True)
class Axes:
    """``up``, ``left``, ``forward`` (3,) unit file axes; ``height`` the rest standing height and
    ``leg`` the mean rest leg length (thigh + shin), both in file units; ``body_left`` and
    ``body_forward`` the body's own left and forward in the floor plane (not snapped to an axis:
    a first frame may face any way)."""

    up: np.ndarray
    left: np.ndarray
    forward: np.ndarray
    height: float
    leg: float
    body_left: np.ndarray
    body_forward: np.ndarray

    def frame(self) -> np.ndarray:
        """``(3, 3)`` matrix whose columns are left, up, forward."""
        return np.stack([self.left, self.up, self.forward], axis=1)

    def up_name(self) -> str:
        return axis_name(self.up)

    def units(self) -> str:
        """The length unit that makes the body between 1.2 m and 2.2 m tall, else "unknown"."""
        for unit, metres in UNITS:
            if 1.2 <= self.height * metres <= 2.2:
                return unit
        return "unknown"


# a standing body's height over its bones' length from the ankle to the head joint (thigh, shin and
# the path from the hips to the head): the head above its joint and the ankle above the floor
# (1.065 on the Xia skeleton, CMU's proportions)
STANDING = 1.065


def bone_height(roles: Roles, leg: float) -> float:
    """The standing height of a body from its bone lengths alone, ``leg`` (``Axes.leg``) and the
    path of rest offsets from the hips to the head, times ``STANDING``: the same for any rest pose
    and joint axes, where a rest pose's own height is not (a crouching or bent rest, bones along
    one axis). A skeleton without a head joint reads the path to the top of its torso
    (``Roles.top``)."""
    sk = roles.skeleton
    j, torso = roles.top(), 0.0
    while j != roles.joints["hips"] and j >= 0:
        torso += float(np.linalg.norm(sk.offsets[j]))
        j = int(sk.parents[j])
    return STANDING * (leg + torso)


def axis_name(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    return AXIS_NAMES[k + (3 if v[k] < 0 else 0)]


def rest_positions(sk: Skeleton) -> np.ndarray:
    """World positions ``(J, 3)`` of the rest pose (every rotation the identity)."""
    rest = Motion(sk, np.tile([1.0, 0.0, 0.0, 0.0], (1, sk.n_joints, 1)), sk.offsets[None].copy(), 1.0)
    return world_positions(rest)[0]


def _snap(v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    k = int(np.argmax(np.abs(v)))
    out[k] = np.sign(v[k]) or 1.0
    return out


def find_axes(roles: Roles, pos: np.ndarray | None = None, name: str = "file", check_upright: bool = True) -> Axes:
    """Axes and size of ``roles``' skeleton in a pose with joint positions ``pos (J, 3)`` (default:
    the rest pose); ``RigError`` when the legs do not point down or the spine does not stand up."""
    p = rest_positions(roles.skeleton) if pos is None else pos
    j = roles.joints
    legs = [p[j[f"{s}_foot"]] - p[j[f"{s}_upper_leg"]] for s in SIDES]
    up = _snap(-np.sum([v / max(np.linalg.norm(v), 1e-12) for v in legs], axis=0))
    splay = max(_angle(-v, up) for v in legs)
    if check_upright and splay > MAX_SPINE_TILT:
        raise RigError(f"{name}: its legs do not point the same way in this pose ({splay:.0f} degrees from "
                       f"{axis_name(-up)}); {HOW_TO_MAP}")
    side = p[j["left_upper_leg"]] - p[j["right_upper_leg"]]
    side = side - (side @ up) * up
    left = _snap(side) if np.linalg.norm(side) > 1e-9 else _snap(np.cross(up, [0.0, 0.0, 1.0]) + 1e-3)
    top = roles.top()  # the head, or the top of the torso where there is none
    spine = p[top] - p[j["hips"]]
    tilt = _angle(spine, up)
    if check_upright and tilt > MAX_SPINE_TILT:
        names = roles.skeleton.names
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: its spine ({names[j['hips']]} to "
                       f"{names[top]}) is {tilt:.0f} degrees from up (its legs point {axis_name(-up)}), "
                       f"so it does not stand on two legs; {HOW_TO_MAP}")
    heights = p @ up
    leg = float(np.mean([np.linalg.norm(p[j[f"{s}_lower_leg"]] - p[j[f"{s}_upper_leg"]])
                         + np.linalg.norm(p[j[f"{s}_foot"]] - p[j[f"{s}_lower_leg"]]) for s in SIDES]))
    body = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else left
    return Axes(up, left, np.cross(left, up), float(heights.max() - heights.min()), leg, body, np.cross(body, up))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Degrees between vectors ``a`` and ``b`` (3,)."""
    c = a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-12)
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def leg_joints(roles: Roles) -> list[int]:
    """The joints whose world positions ``world_axes`` reads: the upper legs and feet."""
    return [roles.joints[f"{s}_{r}"] for s in SIDES for r in ("upper_leg", "foot")]


def axes_step(n_frames: int) -> int:
    """The fit reads how the elbows bend and twist on every this many frames (a few hundred)."""
    return max(1, n_frames // 256)


LEG_FRAMES = 64  # about this many frames, evenly spread, tell ``world_axes`` where the legs point


def legs_step(n_frames: int) -> int:
    """``world_axes`` reads the legs on every this many frames, frame 0 first (``LEG_FRAMES``)."""
    return max(1, n_frames // LEG_FRAMES)


def world_axes(motion: Motion, roles: Roles, fallback: Axes, positions: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The up and left axes ``(3,)`` of the world a clip moves in: up opposite to where its legs
    point on average (an exporter may turn Y-up bones to Z-up in the root's rotation, so the rest
    pose does not tell); left that of the rest pose when up is, else along the hips' line on the
    first frame; snapped to file axes. ``positions``: the world positions ``(T', J, 3)`` of the
    ``leg_joints`` on about ``LEG_FRAMES`` frames spread over the clip, frame 0 first, when the
    caller has them (else on every ``legs_step``-th frame)."""
    if motion.n_frames == 0:
        return fallback.up, fallback.left
    j = roles.joints
    step = legs_step(motion.n_frames)
    p = positions if positions is not None else chain_kinematics(  # the legs' positions only
        replace(motion, rotations=motion.rotations[::step], translations=motion.translations[::step]),
        leg_joints(roles), rotations=False)[1]
    legs = [p[:, j[f"{s}_foot"]] - p[:, j[f"{s}_upper_leg"]] for s in SIDES]
    down = sum((v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)).mean(axis=0) for v in legs)
    up = _snap(-down)
    if np.array_equal(up, fallback.up):  # the rest pose's own axes (exactly, for a clean mapping)
        return up, fallback.left
    side = p[0, j["left_upper_leg"]] - p[0, j["right_upper_leg"]]
    side = side - (side @ up) * up
    left = _snap(side) if np.linalg.norm(side) > 1e-9 else _snap(np.roll(up, 1))
    return up, left
