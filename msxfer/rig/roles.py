"""Joint roles of a humanoid skeleton: names first, then the hierarchy.

The hands, feet and head are found by name (``names.parse``); the hips are where the legs meet,
the chest where the arms meet; each limb's joints are the path from there to its end, named where
the names say (``LeftForeArm``, ``lShin``) and otherwise counted back from the end (the hand's
parent is the forearm). A ``--joint-map`` (role -> joint name) overrides any of this.

Two legs and a spine (hips, and a chest above them) make a humanoid; the rest may be missing
(``Roles.missing``), its chains empty. Without a joint named as a head, the top of the torso (the
end of the neck or spine going up from the chest, off the arms) ends the neck where it is named as
a neck or spine joint or has no neck below it, and otherwise is the head by another name (a
stand-in, ``Roles.stand_ins``); what measures the torso reads its top (``Roles.top``). An arm
without a hand ends at its forearm (named, else counted back from the end of the arm's branch);
with no arms the chest is the top of the spine below the neck and head; a skeleton may lack toes,
a neck or its clavicles.

Each role is a *chain* of joints (``CHAINS``): "bend" chains (spine, neck, clavicle, the bone
from the pelvis to the thigh) may hold any number of joints, a limb segment holds the joint that
starts it and any twist joints before the next segment starts.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..motion import Skeleton
from .names import parse

SIDES = ("left", "right")
LIMB_ROLES = ("shoulder", "upper_arm", "forearm", "hand", "upper_leg", "lower_leg", "foot", "toe")
ROLES = ("hips", "chest", "neck", "head") + tuple(f"{s}_{r}" for s in SIDES for r in LIMB_ROLES)
# role chains in body order: (name, previous chain, "bend" or "segment", axis that fixes the twist)
CHAINS = (("hips", None, "segment", "left"), ("spine", "hips", "bend", "left"), ("neck", "spine", "bend", "left"),
          ("head", "neck", "segment", "left")) + tuple(
    item for s in SIDES for item in (
        (f"{s}_clavicle", "spine", "bend", "forward"), (f"{s}_upper_arm", f"{s}_clavicle", "segment", "forward"),
        (f"{s}_forearm", f"{s}_upper_arm", "segment", "forward"), (f"{s}_hand", f"{s}_forearm", "segment", "forward"),
        (f"{s}_pelvis", "hips", "bend", "left"), (f"{s}_upper_leg", f"{s}_pelvis", "segment", "left"),
        (f"{s}_lower_leg", f"{s}_upper_leg", "segment", "left"), (f"{s}_foot", f"{s}_lower_leg", "segment", "left"),
        (f"{s}_toe", f"{s}_foot", "segment", "left")))
REQUIRED = ("hips", "chest") + tuple(f"{s}_{r}" for s in SIDES for r in ("upper_leg", "lower_leg", "foot"))


class RigError(ValueError):
    """A skeleton whose joint roles cannot be found; the message names the file and what is missing."""


HOW_TO_MAP = ("give --joint-map FILE, a JSON object role -> joint name, e.g. "
              '{"hips": "Pelvis", "left_foot": "L_Ankle", ...}; roles: ' + ", ".join(ROLES))


@dataclass(frozen=True)
class Roles:
    """Joint roles of one skeleton. ``joints``: role -> joint index (roles found only);
    ``chains``: chain name (``CHAINS``) -> joint indices, top first (possibly empty);
    ``stand_ins``: role -> the joint that takes the place of one the skeleton has no joint named
    for (the top of the torso for a head by another name)."""

    skeleton: Skeleton
    joints: dict[str, int]
    chains: dict[str, tuple[int, ...]]
    stand_ins: dict[str, int] = field(default_factory=dict)

    def missing(self) -> list[str]:
        """The roles (``ROLES``, in that order) the skeleton has no joint of its own for: those
        with no joint, and those a stand-in takes (a head the top of the neck plays)."""
        return [r for r in ROLES if r not in self.joints or r in self.stand_ins]

    def top(self) -> int:
        """The top of the torso: the head (or its stand-in), else the top of the neck, else the chest."""
        if "head" in self.joints:
            return self.joints["head"]
        return self.chains["neck"][-1] if self.chains["neck"] else self.joints["chest"]

    def mapped(self) -> set[int]:
        return {j for c in self.chains.values() for j in c}

    def unmapped(self) -> list[str]:
        """Names of the joints no chain holds (fingers, face, a root above the hips, ...)."""
        m = self.mapped()
        return [n for j, n in enumerate(self.skeleton.names) if j not in m]

    def named(self) -> dict[str, str]:
        return {r: self.skeleton.names[j] for r, j in self.joints.items()}


def load_joint_map(path: str | Path) -> dict[str, str]:
    """A joint map file: a JSON object role -> joint name."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise RigError(f"{path}: not a readable JSON joint map ({e})") from None
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise RigError(f"{path}: a joint map is a JSON object role -> joint name")
    unknown = sorted(set(data) - set(ROLES))
    if unknown:
        raise RigError(f"{path}: unknown roles {', '.join(unknown)}; roles: {', '.join(ROLES)}")
    return data


def _path(parents: np.ndarray, top: int, bottom: int) -> list[int] | None:
    """Joints from ``top`` (excluded) down to ``bottom`` (included), or None if ``top`` is not above it."""
    out = [bottom]
    while out[-1] != top:
        p = int(parents[out[-1]])
        if p < 0:
            return None
        out.append(p)
    return out[:-1][::-1]


def _lca(parents: np.ndarray, joints: list[int]) -> int:
    chains = []
    for j in joints:
        up = [j]
        while parents[up[-1]] >= 0:
            up.append(int(parents[up[-1]]))
        chains.append(up[::-1])
    k = 0
    while all(len(c) > k + 1 for c in chains) and len({c[k + 1] for c in chains}) == 1:
        k += 1
    return chains[0][k]


def _by_name(kinds, kind: str, side: str | None, parents: np.ndarray) -> int | None:
    """The highest joint of that kind and side (a hand above its fingers' "hand" joints)."""
    hits = [j for j, (k, s) in enumerate(kinds) if k == kind and s == side]
    return next((j for j in hits if not any(a in hits for a in _ancestors(parents, j))), None)


def _ancestors(parents: np.ndarray, j: int):
    p = int(parents[j])
    while p >= 0:
        yield p
        p = int(parents[p])


def _index_of(sk: Skeleton, joint_map: dict[str, str] | None, name: str) -> dict[str, int]:
    out = {}
    for role, joint in (joint_map or {}).items():
        if joint not in sk.names:
            raise RigError(f"{name}: the joint map names {joint!r} for {role}, but the file has no such joint")
        out[role] = sk.names.index(joint)
    return out


def _ends(sk: Skeleton, kinds, fixed: dict[str, int]) -> dict[str, int | None]:
    """Head, hands and feet: from the joint map, else by name (None where neither gives one)."""
    found = {"head": fixed.get("head", _by_name(kinds, "head", None, sk.parents))}
    for s in SIDES:
        for kind in ("hand", "foot"):
            role = f"{s}_{kind}"
            found[role] = fixed.get(role, _by_name(kinds, kind, s, sk.parents))
    return found


def _segment(chain: list[int], kinds, kind: str, before: int, fixed: int | None, parents) -> int:
    """The joint of ``chain`` that starts the segment of ``kind``, above position ``before``: the
    joint map's, else the first one named so, else the parent of the joint at ``before``."""
    if fixed is not None:
        return fixed
    named = [j for j in chain[:before] if kinds[j][0] == kind]
    return named[0] if named else int(parents[chain[before]])


_COUNT = {1: "one", 2: "two", 3: "three"}


def _limb(sk: Skeleton, kinds, top: int, end: int, names: tuple[str, ...], fixed: dict[str, int],
          label: str) -> dict[str, list[int]] | str:
    """Chains of one limb from ``top`` (the chest or the hips) to ``end`` (a hand, a forearm where
    the arm has no hand, or a foot): ``names`` its bend chain then its segments above the end's,
    each named where the names say and otherwise counted back from the end; {bend chain, each
    segment, "end"}, or why not."""
    bend, *segments = names
    chain = _path(sk.parents, top, end)
    if chain is None or len(chain) < len(segments) + 1:
        return f"{label}: {sk.names[end]} is not {_COUNT[len(segments)]} joints below {sk.names[top]}"
    out, before = {"end": [end]}, len(chain) - 1
    for k, seg in enumerate(reversed(segments)):
        j = _segment(chain, kinds, seg.split("_", 1)[1], before, fixed.get(seg), sk.parents)
        if j not in chain[:before]:
            return (f"{label}: {sk.names[j]} is not between {sk.names[top]} and {sk.names[end]}" if k == 0
                    else f"{label}: {sk.names[j]} is not above {sk.names[chain[before]]}")
        at = chain.index(j)
        if at < 1 and k < len(segments) - 1:
            above = segments[len(segments) - 2 - k].split("_", 1)[1].replace("_", " ")
            return f"{label}: no {above} above {sk.names[j]}"
        out[seg], before = chain[at:before], at
    out[bend] = chain[:before]
    return out


def _children(parents: np.ndarray, j: int) -> list[int]:
    return [int(c) for c in np.flatnonzero(parents == j)]


def _reach(sk: Skeleton) -> np.ndarray:
    """``(J,)``: per joint the rest bone length of the longest path down from it to a leaf."""
    out = np.zeros(sk.n_joints)
    bones = np.linalg.norm(sk.offsets, axis=1)
    for j in range(sk.n_joints - 1, 0, -1):  # parents before children
        p = int(sk.parents[j])
        if p >= 0:
            out[p] = max(out[p], bones[j] + out[j])
    return out


_TORSO = ("spine", "neck", "head")
_ARM = ("shoulder", "upper_arm", "forearm", "hand")


def _down(sk: Skeleton, kinds, start: int, exclude: set[int], reach: np.ndarray) -> int:
    """The end of the chain that goes down from ``start`` through joints not in ``exclude``: at
    each joint its child named as a torso joint, else its child with the longest reach; from
    ``start`` on while a joint has one such child (a head's face joints end it)."""
    bones = np.linalg.norm(sk.offsets, axis=1)
    j, first = start, True
    while True:
        kids = [c for c in _children(sk.parents, j) if c not in exclude]
        named = [c for c in kids if kinds[c][0] in _TORSO]
        if not kids or (not first and len(kids) > 1 and len(named) != 1):
            return j
        j, first = max(named or kids, key=lambda c: bones[c] + reach[c]), False


def _torso_top(sk: Skeleton, kinds, start: int, exclude: set[int], reach: np.ndarray) -> int | None:
    """The top of the torso above ``start`` (the hips, or the chest), on no joint of ``exclude``
    (the legs, the arms): the end of the neck or spine going up, or None where nothing with a
    bone goes up from ``start``."""
    top = _down(sk, kinds, start, exclude, reach)
    if top == start or not np.any(np.linalg.norm(sk.offsets[_path(sk.parents, start, top)], axis=1) > 0):
        return None
    return top


def _arm_end(sk: Skeleton, kinds, fixed: dict[str, int], side: str, hand: int | None,
             reach: np.ndarray) -> tuple[int, str] | None:
    """The joint an arm ends at and its role: the hand; else the forearm (named), the arm
    having no hand; else the end of the branch below the upper arm or the shoulder (named), the
    forearm then counted back from there. None for a side with no arm."""
    if hand is not None:
        return hand, "hand"
    fore = fixed.get(f"{side}_forearm", _by_name(kinds, "forearm", side, sk.parents))
    if fore is not None:
        return fore, "forearm"
    for kind in ("upper_arm", "shoulder"):
        top = fixed.get(f"{side}_{kind}", _by_name(kinds, kind, side, sk.parents))
        if top is not None:
            end = _down(sk, kinds, top, set(), reach)
            return (end, "forearm") if end != top else None
    return None


def _chest(sk: Skeleton, kinds, fixed: dict[str, int], hips: int, head: int | None,
           arms: dict[str, tuple[int, str] | None], legs: set[int], reach: np.ndarray) -> int | None:
    """Where the arms meet (with one arm, where it meets the neck, else where it starts); with no
    arms, the top of the spine below the neck and head. None where nothing goes up from the hips."""
    if "chest" in fixed:
        return fixed["chest"]
    parents = sk.parents
    ends = [a[0] for a in arms.values() if a is not None]
    if len(ends) == 2:
        chest = _lca(parents, ends)
        if head is not None and _path(parents, chest, head) is None:
            chest = _lca(parents, ends + [head])
        return chest
    if ends and head is not None:
        return _lca(parents, ends + [head])
    if ends:  # one arm and no head: where the arm branches off (a neck above), else above its upper arm
        side = next(s for s in SIDES if arms[s] is not None)
        path = [hips] + (_path(parents, hips, ends[0]) or [])
        named = [k for k, j in enumerate(path) if kinds[j] in {(r, side) for r in _ARM}]
        k = max(1, named[0] if named else len(path) - (3 if arms[side][1] == "hand" else 2))
        for j in reversed(path[:k]):
            if j == hips or len([c for c in _children(parents, j) if c not in legs]) > 1:
                return j
        return path[k - 1]
    top = head if head is not None else _torso_top(sk, kinds, hips, legs, reach)
    if top is None:
        return None
    j = int(parents[top]) if head is not None else top
    while j >= 0 and j != hips and kinds[j][0] in ("neck", "head"):
        j = int(parents[j])
    return j


def _is_head(sk: Skeleton, kinds, chest: int, top: int) -> bool:
    """Whether ``top``, the top of the torso of a skeleton with no joint named as a head, is its
    head by another name rather than the top of its neck: not named as a neck or spine joint,
    and a bone below it above the chest's (a neck between the chest and the head). A head's own
    bone, to the top of the skull, is an End Site, which a skeleton does not keep."""
    bones = np.linalg.norm(sk.offsets[_path(sk.parents, chest, top)], axis=1)
    return kinds[top][0] not in ("neck", "spine") and int(np.sum(bones > 1e-6 * max(bones.max(), 1e-12))) >= 2


def find_roles(sk: Skeleton, joint_map: dict[str, str] | None = None, name: str = "file") -> Roles:
    """The joint roles of ``sk``; raises ``RigError`` naming what could not be found.

    Two legs and a spine make a humanoid: a head, neck, arms, hands or toes the skeleton lacks are
    left out (their chains empty, ``Roles.missing``); see the module's docstring for how the top of
    a torso without a head joint, an arm without a hand and a chest without arms are found."""
    kinds = [parse(n) for n in sk.names]
    fixed = _index_of(sk, joint_map, name)
    ends = _ends(sk, kinds, fixed)
    if any(ends[f"{s}_foot"] is None for s in SIDES):
        missing = [r.replace("_", " ") for r, j in ends.items() if j is None]
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: no joint found for the "
                       f"{', '.join(missing)}; {HOW_TO_MAP}")
    reach = _reach(sk)
    hips = fixed.get("hips", _lca(sk.parents, [ends[f"{s}_foot"] for s in SIDES]))
    chains: dict[str, tuple[int, ...]] = {chain: () for chain, *_ in CHAINS}
    chains["hips"] = (hips,)
    problems, legs = [], set()
    for s in SIDES:
        limb = _limb(sk, kinds, hips, ends[f"{s}_foot"], (f"{s}_pelvis", f"{s}_upper_leg", f"{s}_lower_leg"),
                     fixed, f"{s} leg")
        if isinstance(limb, str):
            problems.append(limb)
            continue
        limb[f"{s}_foot"] = limb.pop("end")
        chains.update({k: tuple(v) for k, v in limb.items()})
        legs.update(j for v in limb.values() for j in v)
        toe = fixed.get(f"{s}_toe", _toe(sk, kinds, ends[f"{s}_foot"]))
        chains[f"{s}_toe"] = () if toe is None else (toe,)
    if problems:
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: {'; '.join(problems)}; {HOW_TO_MAP}")
    arms = {s: _arm_end(sk, kinds, fixed, s, ends[f"{s}_hand"], reach) for s in SIDES}
    head = ends["head"]
    chest = _chest(sk, kinds, fixed, hips, head, arms, legs, reach)
    spine = None if chest is None or chest in legs else [] if chest == hips else _path(sk.parents, hips, chest)
    if spine is None or (chest == hips and not any(arms.values())):
        where = "" if chest is None or chest == hips else f" ({sk.names[chest]} is not above it)"
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: no spine above the hips "
                       f"({sk.names[hips]}){where}; {HOW_TO_MAP}")
    chains["spine"] = tuple(spine)
    arm_joints: set[int] = set()
    for s in SIDES:
        if arms[s] is None:
            continue
        end, role = arms[s]
        names = (f"{s}_clavicle", f"{s}_upper_arm") + ((f"{s}_forearm",) if role == "hand" else ())
        limb = _limb(sk, kinds, chest, end, names, fixed, f"{s} arm")
        if isinstance(limb, str):
            problems.append(limb)
            continue
        limb[f"{s}_{role}"] = limb.pop("end")
        chains.update({k: tuple(v) for k, v in limb.items()})
        arm_joints.update(j for v in limb.values() for j in v)
    stand_ins = {}
    if head is None:
        top = _torso_top(sk, kinds, chest, legs | arm_joints, reach)
        if top is not None and _is_head(sk, kinds, chest, top):
            head = stand_ins["head"] = top
        elif top is not None:
            chains["neck"] = tuple(_path(sk.parents, chest, top))
    if head is not None:
        neck = _path(sk.parents, chest, head)
        if neck is None:
            problems.append(f"the arms meet at {sk.names[chest]}, which is not above the head and below the hips "
                            f"({sk.names[hips]})")
        else:
            chains["neck"], chains["head"] = tuple(neck[:-1]), (head,)
    if problems:
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: {'; '.join(problems)}; {HOW_TO_MAP}")
    return Roles(sk, _role_joints(chains, chest), chains, stand_ins)


def _toe(sk: Skeleton, kinds, foot: int) -> int | None:
    """The foot's child named as a toe, else its only child with a bone."""
    children = [int(c) for c in np.flatnonzero(sk.parents == foot)]
    named = [c for c in children if kinds[c][0] == "toe"]
    if named:
        return named[0]
    boned = [c for c in children if np.linalg.norm(sk.offsets[c]) > 0]
    return boned[0] if len(boned) == 1 else None


def _role_joints(chains: dict[str, tuple[int, ...]], chest: int) -> dict[str, int]:
    """Role -> joint index: the first joint of each chain (``shoulder`` for the clavicle chain)."""
    out = {"chest": chest}
    for chain, joints in chains.items():
        if not joints or chain == "spine":
            continue
        role = chain.replace("clavicle", "shoulder")
        if role in ROLES:
            out[role] = joints[0]
    return out
