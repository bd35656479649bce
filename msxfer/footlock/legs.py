"""The legs of a skeleton for the foot lock, found by joint name.

A leg is an ankle (a joint whose name has "foot" or "ankle", not "toe", and no such joint above it),
its parent the knee, its grandparent the hip, and the ankle's child named "toe" if any; its label is
the side the ankle's name says (``side_of``), or for a second ankle on one side its own name.
``msxfer.rig`` finds legs by role instead.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..motion import Motion, Skeleton

ANKLE_WORDS = ("foot", "ankle")
_TINY = 1e-9


@dataclass(frozen=True)
class Leg:
    """Joint indices of one leg: hip (upper leg), knee, ankle and the ankle's toe child (or None)."""

    label: str
    hip: int
    knee: int
    ankle: int
    toe: int | None


def side_of(name: str) -> str:
    """The side a joint name says (``LeftFoot``, ``l_ankle``, ``lFoot``, ``Bip01_R_Foot``, ``foot.R``):
    "left", "right", else the name itself."""
    low = name.lower()
    for side in ("left", "right"):
        if side in low:
            return side
    sep = r"[_.:\-\s]"
    m = (re.match(rf"([lr])(?:{sep}|(?=[A-Z]))", low[:1] + name[1:])  # l_ankle, LFoot, lFoot
         or re.match(r"([lr])(?:foot|ankle|shin|thigh|leg|knee|toe|hip)", low)  # lfoot, rthigh
         or re.search(rf"{sep}([lr]){sep}", low)  # bip01_r_foot
         or re.search(rf"{sep}([lr])$", low))  # foot.r
    return {"l": "left", "r": "right"}[m.group(1)] if m else name


def find_legs(motion: Motion) -> tuple[list[Leg], dict[str, str]]:
    """The legs of ``motion``'s skeleton, and why each side that has none was skipped."""
    sk: Skeleton = motion.skeleton
    names = [n.lower() for n in sk.names]
    is_ankle = [any(w in n for w in ANKLE_WORDS) and "toe" not in n for n in names]
    legs, skipped = [], {}
    for a in range(sk.n_joints):
        if not is_ankle[a] or any(is_ankle[p] for p in ancestors(sk.parents, a)):
            continue
        label = side_of(sk.names[a])
        if label in skipped or any(leg.label == label for leg in legs):
            label = sk.names[a]  # a second ankle on one side: known by its own name
        knee = int(sk.parents[a])
        hip = int(sk.parents[knee]) if knee >= 0 else -1
        if hip < 0 or sk.parents[hip] < 0:
            skipped[label] = f"{sk.names[a]}: chain too short (needs a hip that is not the root and a knee)"
        elif np.linalg.norm(motion.translations[:, [knee, a]], axis=-1).min(initial=np.inf) <= _TINY:
            skipped[label] = f"{sk.names[a]}: a leg bone of zero length"
        else:
            toes = [c for c in np.flatnonzero(sk.parents == a) if "toe" in names[c]]
            legs.append(Leg(label, hip, knee, a, int(toes[0]) if toes else None))
    for side in ("left", "right"):
        if side not in skipped and all(leg.label != side for leg in legs):
            skipped[side] = "no foot or ankle joint"
    return legs, skipped


def ancestors(parents: np.ndarray, j: int):
    """The joints above ``j``, nearest first."""
    p = int(parents[j])
    while p >= 0:
        yield p
        p = int(parents[p])
