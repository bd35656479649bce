"""Roles confirmed by the motion's geometry: where a name and the body disagree, the body wins.

A name is a guess: a game-engine skeleton may have a zero-length ``Hip_L`` above the bone across
the pelvis, named like a thigh, with ``UpperLeg_L`` below it the real thigh. The body tells them
apart: a thigh is one rigid bone from the hip to the knee, so the hip-knee distance never changes,
while from the pelvis's middle to the knee it changes as the thigh swings. So each upper limb
segment starts at the highest joint above the knee (or elbow) whose distance to it stays the same
over the clip (twist joints along the bone keep it too). Read from joint positions, the answer is
the same on any rig of the same body. A clip whose limb never moves cannot tell, and keeps the names.
"""
from __future__ import annotations

import numpy as np

from ..motion import Motion
from .roles import SIDES, Roles, find_roles
from .world import sampled_kinematics

RIGID = 1e-3  # a distance that changes by less than this share of itself over the clip is a bone's (BVH text: 1e-6)
MAX_FRAMES = 128
_SEGMENTS = (("upper_leg", "lower_leg", "hips"), ("upper_arm", "forearm", "chest"))


def confirm_roles(motion: Motion, roles: Roles, joint_map: dict[str, str] | None, name: str
                  ) -> tuple[Roles, dict[str, tuple[str, str]]]:
    """``roles`` with each upper limb segment moved to where the motion's geometry puts it, and per
    role moved the joint its name gave and the joint the geometry gives. Roles a joint map names
    are kept."""
    sk = roles.skeleton
    lows = [roles.joints[f"{side}_{lower}"] for side in SIDES for _, lower, _ in _SEGMENTS
            if f"{side}_{lower}" in roles.joints]
    pos = sampled_kinematics(motion, MAX_FRAMES, lows)[1]  # the limbs down to the knees and elbows
    moved = {}
    for side in SIDES:
        for upper, lower, top in _SEGMENTS:
            role = f"{side}_{upper}"
            if role in (joint_map or {}) or f"{side}_{lower}" not in roles.joints:
                continue  # a role the map gives, or a limb the skeleton lacks
            geo = _rigid_top(pos, sk.parents, roles.joints[f"{side}_{lower}"], roles.joints[top])
            if geo is not None and geo != roles.joints[role]:
                moved[role] = geo
    if not moved:
        return roles, {}
    confirmed = find_roles(sk, {**(joint_map or {}), **{r: sk.names[j] for r, j in moved.items()}}, name)
    return confirmed, {r: (sk.names[roles.joints[r]], sk.names[j]) for r, j in moved.items()}


def _rigid_top(pos: np.ndarray, parents: np.ndarray, low: int, top: int) -> int | None:
    """The highest joint between ``top`` (excluded) and ``low`` whose distance to ``low`` stays
    fixed over the frames ``pos (T, J, 3)``, joints in between included; None when every joint up
    to ``top`` keeps its distance (a limb that never moves says nothing)."""
    found, a = None, int(parents[low])
    while a >= 0 and a != top:
        d = np.linalg.norm(pos[:, low] - pos[:, a], axis=-1)
        if d.size == 0 or d.max() - d.min() > RIGID * max(d.mean(), 1e-12):
            return found
        if d.mean() > 0:
            found = a
        a = int(parents[a])
    return None
