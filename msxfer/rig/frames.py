"""Bone frames: the orientation of a bone in the world, from its direction and a body axis.

A bone frame is a rotation whose first column is the bone's direction (toward the next joint of
its limb) and whose second is a body axis (left for the torso and legs, forward for the arms)
made orthogonal to it: the same convention on every skeleton, so two skeletons' frames can be
matched whatever their joint axes. ``reference_pose`` picks the pose those frames are read in.
"""
from __future__ import annotations

import numpy as np

from .. import rotations as rot
from ..motion import Motion, forward_kinematics
from .roles import CHAINS, SIDES, Roles

_EPS = 1e-6
LIMBS = (("hips", "spine", "neck", "head"),) + tuple(
    limb for s in SIDES for limb in ((f"{s}_clavicle", f"{s}_upper_arm", f"{s}_forearm", f"{s}_hand"),
                                     (f"{s}_pelvis", f"{s}_upper_leg", f"{s}_lower_leg", f"{s}_foot", f"{s}_toe")))


def frame_quats(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """Quaternions ``(N, 4)`` of the frames (primary, secondary made orthogonal, their cross
    product) of ``primary (N, 3)`` and ``secondary (N, 3)``."""
    e1 = primary / np.linalg.norm(primary, axis=-1, keepdims=True)
    e2 = secondary - np.sum(secondary * e1, axis=-1, keepdims=True) * e1
    weak = np.linalg.norm(e2, axis=-1) < _EPS  # the body axis lies along the bone: any other axis will do
    if weak.any():
        other = np.roll(secondary[weak], 1, axis=-1)
        e2[weak] = other - np.sum(other * e1[weak], axis=-1, keepdims=True) * e1[weak]
    e2 = e2 / np.linalg.norm(e2, axis=-1, keepdims=True)
    return rot.from_matrix(np.stack([e1, e2, np.cross(e1, e2)], axis=-1))


def limb_order(roles: Roles) -> dict[int, list[int]]:
    """Per chain joint, the joints after it along its limb (hips, spine, neck, head; clavicle ...
    hand; pelvis ... toe)."""
    after = {}
    for limb in LIMBS:
        joints = [j for chain in limb for j in roles.chains[chain]]
        for k, j in enumerate(joints):
            after[j] = joints[k + 1:]
    return after


def bone_frames(roles: Roles, pos: np.ndarray, left: np.ndarray, forward: np.ndarray) -> dict[int, np.ndarray]:
    """World bone frame ``(4,)`` of every chain joint, in a pose with joint positions ``pos (J, 3)``.

    A joint's bone points to the first joint after it along its limb that is not at the same place;
    the last joints (head, hands, toes) take the direction of the joint before them."""
    after = limb_order(roles)
    tiny = _EPS * _size(pos)
    joints, dirs, refs = [], {}, []
    for chain, _, _, axis in CHAINS:
        for j in roles.chains[chain]:
            d = next((pos[k] - pos[j] for k in after[j] if np.linalg.norm(pos[k] - pos[j]) > tiny), None)
            if d is None:
                parent = int(roles.skeleton.parents[j])
                d = dirs.get(parent, pos[j] - pos[parent] if parent >= 0 else forward)
            joints.append(j)
            dirs[j] = d
            refs.append(forward if axis == "forward" else left)
    q = frame_quats(np.array([dirs[j] for j in joints]), np.array(refs))
    return dict(zip(joints, q))


def _size(pos: np.ndarray) -> float:
    return float(np.ptp(pos, axis=0).max()) or 1.0


def reference_pose(motion: Motion | None, frame: int | None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``(J, 4)`` and positions ``(J, 3)`` of the rest pose (``frame`` None) or of
    one frame of ``motion``."""
    sk = motion.skeleton
    if frame is None:
        ident = np.tile([1.0, 0.0, 0.0, 0.0], (1, sk.n_joints, 1))
        g, p = forward_kinematics(Motion(sk, ident, sk.offsets[None].copy(), 1.0))
    else:
        g, p = forward_kinematics(Motion(sk, motion.rotations[frame:frame + 1], motion.translations[frame:frame + 1],
                                         motion.frame_time))
    return g[0], p[0]
