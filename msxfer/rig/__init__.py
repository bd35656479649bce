"""Any humanoid skeleton: joint roles, up axis and units, retargeting onto a checkpoint's skeleton.

``checkpoint_rig(motion, ck)`` is the one entry point the pipeline uses: a ``Rig`` whose ``onto``
and ``back`` wrap the model. A checkpoint with motion frames (``motion_frames``) reads every file
by them, its own skeleton's too, so the same movement on any rig gives the model the same input;
with one without them (the shipped ones) a file already on its skeleton goes through as it is (None).
"""
from __future__ import annotations

import numpy as np

from .axes import Axes, find_axes
from .fit import fit_rig, is_native
from .mapping import Rig
from .roles import ROLES, RigError, Roles, find_roles, load_joint_map

__all__ = ["Axes", "Rig", "RigError", "Roles", "ROLES", "checkpoint_rig", "find_axes", "find_roles", "fit_rig",
           "is_native", "load_joint_map", "lock_feet_by_role", "role_lock_job", "body_joints", "rest_roles", "stand_up"]


def checkpoint_rig(motion, ck, joint_map: dict[str, str] | None = None, name: str = "file") -> Rig | None:
    """The mapping of ``motion``'s skeleton onto checkpoint ``ck``'s, or None when it is the
    checkpoint's own (and no joint map is given). Raises ``RigError`` for a skeleton it cannot map."""
    frames = getattr(ck, "motion_frames", None)
    if frames is None and joint_map is None and is_native(motion, ck.skeleton):
        return None
    return fit_rig(motion, ck.skeleton, ck.x_norm.mean.reshape(-1, 4), joint_map, name, frames)


def rest_roles(skeleton):
    """``(Roles, Axes)`` of a skeleton read from its rest pose (cached per skeleton), or None when
    its roles cannot be found."""
    from .fit import _rest_roles, skeleton_key

    return _rest_roles(*skeleton_key(skeleton))


def body_joints(skeleton) -> set[int]:
    """The joints of a checkpoint's skeleton that have a role (empty for a skeleton with no roles)."""
    from .fit import _checkpoint_side, skeleton_key

    try:
        roles = _checkpoint_side(*skeleton_key(skeleton))[0]
    except RigError:
        return set()
    return roles.mapped()


def roleless_joints(skeleton) -> np.ndarray:
    """The joints of a checkpoint's skeleton that have no role (fingers, face), ``(n,)``; none for a
    skeleton with no roles at all."""
    body = body_joints(skeleton)
    return np.array([j for j in range(len(skeleton.names)) if body and j not in body], dtype=np.int64)


def lock_feet_by_role(output, content, rig: Rig, in_place: bool = False):
    """``footlock.lock_feet`` with the legs found by role and the file's own up axis and size."""
    from ..footlock import lock_feet_many

    return lock_feet_many([role_lock_job(output, content, rig)], in_place=in_place)[0]


def role_lock_job(output, content, rig: Rig):
    """A ``footlock.LockJob`` of ``output`` against ``content`` on a mapped file's own skeleton: its
    legs found by role, its own up axis and body height, and its knees turning about the training
    data's hinge as the checkpoint's do (``Rig.typical_knees``)."""
    from ..footlock import LockJob
    from ..footlock.legs import Leg

    j = rig.roles.joints
    legs = [Leg(side, j[f"{side}_upper_leg"], j[f"{side}_lower_leg"], j[f"{side}_foot"], j.get(f"{side}_toe"))
            for side in ("left", "right")]
    return LockJob(output, content, rig.typical_knees(), legs, np.asarray(rig.up), rig.axes.height)


def stand_up(motions: list, name: str = "motion") -> list:
    """``motions`` turned so that each one's world up is +Y and scaled so that each is as tall as the
    first humanoid among them (for the preview: a metre-unit Z-up take beside a Xia clip). Motions
    whose roles cannot be found, or already upright at that height, are returned as they are."""
    from .. import rotations as rot
    from .axes import world_axes
    from .fit import choose_reference

    out, height = [], None
    for m in motions:
        try:
            roles = find_roles(m.skeleton, None, name)
            axes = choose_reference(m, roles, name, check_upright=True)[2]
        except RigError:
            out.append(m)
            continue
        up, _ = world_axes(m, roles, axes)
        height = height or axes.height
        k = height / axes.height
        turn = rot.normalize(np.concatenate([[1.0 + up[1]], np.cross(up, [0.0, 1.0, 0.0])]))
        if up[1] < -0.5:  # upside down: a half turn about X
            turn = np.array([0.0, 1.0, 0.0, 0.0])
        if np.allclose(turn, [1.0, 0.0, 0.0, 0.0]) and k == 1.0:
            out.append(m)
            continue
        rots, trans = m.rotations.copy(), m.translations * k
        rots[:, 0] = rot.multiply(turn, m.rotations[:, 0])
        trans[:, 0] = rot.rotate(np.broadcast_to(turn, trans[:, 0].shape[:-1] + (4,)), trans[:, 0])
        out.append(m.copy(rotations=rots, translations=trans))
    return out
