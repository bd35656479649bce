"""The forearms' twist and the elbows' hinge: swing-twist geometry, and what the fit changes in a
``Rig`` for a forearm that twists, or an elbow that bends, unlike the training data's."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import rotations as rot
from ..legik import knee_hinge
from .roles import SIDES

if TYPE_CHECKING:  # annotations only: the mapping reads ``twist_about`` from here
    from .mapping import Rig


TWIST_SLACK = np.radians(10.0)  # a forearm twisting this far from the training data's is given its twist


def twist_about(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The twist ``(..., 4)`` of rotations ``q (..., 4)`` about ``axis (3,)`` (swing-twist), w >= 0."""
    t = np.concatenate([q[..., :1], (q[..., 1:] @ axis)[..., None] * axis], axis=-1)
    t = rot.normalize(t)
    return t * np.where(t[..., :1] < 0, -1.0, 1.0)


def untwist_forearms(rig: Rig, local: np.ndarray) -> None:
    """Forearms whose twist about their own bone (the palm turning) leaves the training data's by
    more than ``TWIST_SLACK`` are given the training mean's twist for the model; the file keeps its
    own (``back`` applies world changes), so the elbow is styled instead of held. The training data's
    forearms hardly twist; another rig's rest pose may turn the palm another way (Bandai-Namco).
    ``local``: ``forearm_locals`` on the clip's frames (or some of them)."""
    out = []
    for k, side in enumerate(SIDES):
        j = rig.ck_roles.joints[f"{side}_forearm"]
        if np.any(_twist_cosines(local[k], rig.fill[j], rig._twist_axis(j)) < np.cos(TWIST_SLACK / 2)):
            out.append(j)
    rig.untwist = tuple(out)


def _twist_cosines(q: np.ndarray, ref: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``(T,)``: per rotation of ``q (T, 4)`` the cosine of half the angle between its twist about
    ``axis (3,)`` and that of ``ref (4,)`` (``twist_about``), made positive: two twists about one axis
    differ by a twist whose w is ``w1 w2 + s1 s2`` (their half-angles' cosines and sines)."""
    def half(r):  # the twist's cos and sin of half its angle, w >= 0
        w, s = r[..., 0], r[..., 1:] @ axis
        n = np.maximum(np.sqrt(w * w + s * s), 1e-12)
        sign = np.where(w < 0, -1.0, 1.0)
        return sign * w / n, sign * s / n
    (w1, s1), (w2, s2) = half(q), half(np.asarray(ref, dtype=float))
    return np.abs(w1 * w2 + s1 * s2)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` of two 3-vectors (``np.cross`` costs more than the product on one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


HINGE_SLACK = np.radians(20.0)  # elbows and knees whose hinge is this close to the training data's are left
MIN_BEND = np.radians(30.0)  # a limb that bends less than this does not tell its hinge well enough


def align_hinges(rig: Rig, local: np.ndarray) -> bool:
    """Turn each arm's upper arm and forearm about the arm's rest axis so that the elbow's hinge, as
    the clip bends it, lies where the training data's does.

    A rest pose says where a bone points but not how it is turned about itself: a CMU conversion's
    arms, read with the same convention as the training skeleton's, bend their elbows about an axis
    30 degrees away, which the network has never seen (measured: 33 sd). Bone directions do not
    change (the turn is about the bone), only which way the joint's rotation reads as a hinge.
    ``local``: as for ``untwist_forearms``. Returns whether any arm was turned."""
    sk = rig.ck_skeleton
    turned = False
    for k, side in enumerate(SIDES):
        for upper, lower in (("upper_arm", "forearm"),):  # knees: measured within 9 degrees on every wild file
            u, low = rig.ck_roles.joints[f"{side}_{upper}"], rig.ck_roles.joints[f"{side}_{lower}"]
            b = sk.offsets[low] / np.linalg.norm(sk.offsets[low])  # the limb's rest axis
            h, h0 = knee_hinge(local[k], MIN_BEND), knee_hinge(rig.fill[low][None], 1e-3)
            if h is None or h0 is None:
                continue
            h, h0 = h - (h @ b) * b, h0 - (h0 @ b) * b
            angle = float(np.arctan2(_cross(h0, h) @ b, h0 @ h))
            if abs(angle) > HINGE_SLACK:
                turn = rot.conjugate(rot.from_axis_angle(b, angle))
                for j in (u, low):
                    rig.frames_c[j] = rot.multiply(turn, rig.frames_c[j])
                rig._plan = None  # its matrices read frames_c
                turned = True
    return turned
