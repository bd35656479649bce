"""Joint roles of a humanoid skeleton: names first, then the hierarchy.

The hands, feet and head are found by name (``names.parse``); the hips are where the legs meet,
the chest where the arms meet; each limb's joints are the path from there to its end, named where
the names say (``LeftForeArm``, ``lShin``) and otherwise counted back from the end (the hand's
parent is the forearm). A ``--joint-map`` (role -> joint name) overrides any of this.

Each role is a *chain* of joints (``CHAINS``): "bend" chains (spine, neck, clavicle, the bone
from the pelvis to the thigh) may hold any number of joints, a limb segment holds the joint that
starts it and any twist joints before the next segment starts.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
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
REQUIRED = ("hips", "head") + tuple(f"{s}_{r}" for s in SIDES for r in ("upper_arm", "forearm", "hand",
                                                                          "upper_leg", "lower_leg", "foot"))


class RigError(ValueError):
    """A skeleton whose joint roles cannot be found; the message names the file and what is missing."""


HOW_TO_MAP = ("give --joint-map FILE, a JSON object role -> joint name, e.g. "
              '{"hips": "Pelvis", "left_foot": "L_Ankle", ...}; roles: ' + ", ".join(ROLES))


@dataclass(frozen=True)
class Roles:
    """Joint roles of one skeleton. ``joints``: role -> joint index (roles found only);
    ``chains``: chain name (``CHAINS``) -> joint indices, top first (possibly empty)."""

    skeleton: Skeleton
    joints: dict[str, int]
    chains: dict[str, tuple[int, ...]]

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
    """Head, hands and feet: from the joint map, else by name."""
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


def _limb(sk: Skeleton, kinds, top: int, end: int, names: tuple[str, str, str], fixed: dict[str, int],
          label: str) -> dict[str, list[int]] | str:
    """Chains of one limb from ``top`` (the chest or the hips) to ``end`` (a hand or a foot):
    {bend chain, upper segment, lower segment, end}, or why not."""
    chain = _path(sk.parents, top, end)
    if chain is None or len(chain) < 3:
        return f"{label}: {sk.names[end]} is not two joints below {sk.names[top]}"
    bend, upper, lower = names
    j_low = _segment(chain, kinds, lower.split("_", 1)[1], len(chain) - 1, fixed.get(lower), sk.parents)
    if j_low not in chain[:-1]:
        return f"{label}: {sk.names[j_low]} is not between {sk.names[top]} and {sk.names[end]}"
    k_low = chain.index(j_low)
    if k_low < 1:
        return f"{label}: no {upper.split('_', 1)[1].replace('_', ' ')} above {sk.names[j_low]}"
    j_up = _segment(chain, kinds, upper.split("_", 1)[1], k_low, fixed.get(upper), sk.parents)
    if j_up not in chain[:k_low]:
        return f"{label}: {sk.names[j_up]} is not above {sk.names[j_low]}"
    k_up = chain.index(j_up)
    return {bend: chain[:k_up], upper: chain[k_up:k_low], lower: chain[k_low:-1], "end": [end]}


def find_roles(sk: Skeleton, joint_map: dict[str, str] | None = None, name: str = "file") -> Roles:
    """The joint roles of ``sk``; raises ``RigError`` naming what could not be found."""
    kinds = [parse(n) for n in sk.names]
    fixed = _index_of(sk, joint_map, name)
    ends = _ends(sk, kinds, fixed)
    missing = [r.replace("_", " ") for r, j in ends.items() if j is None]
    if missing:
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: no joint found for the "
                       f"{', '.join(missing)}; {HOW_TO_MAP}")
    feet = [ends[f"{s}_foot"] for s in SIDES]
    hands = [ends[f"{s}_hand"] for s in SIDES]
    hips = fixed.get("hips", _lca(sk.parents, feet))
    chest = fixed.get("chest", _lca(sk.parents, hands))
    if _path(sk.parents, chest, ends["head"]) is None:
        chest = _lca(sk.parents, hands + [ends["head"]])
    spine = _path(sk.parents, hips, chest) if chest != hips else []
    neck = _path(sk.parents, chest, ends["head"])
    problems = []
    if spine is None or neck is None:
        problems.append(f"the hands meet at {sk.names[chest]}, which is not above the head and below the hips "
                        f"({sk.names[hips]})")
    chains = {"hips": (hips,), "spine": tuple(spine or ()), "neck": tuple((neck or [])[:-1]), "head": (ends["head"],)}
    for s in SIDES:
        parts = [(chest, ends[f"{s}_hand"], (f"{s}_clavicle", "upper_arm", "forearm"), f"{s} arm"),
                 (hips, ends[f"{s}_foot"], (f"{s}_pelvis", "upper_leg", "lower_leg"), f"{s} leg")]
        for top, end, (bend, upper, lower), label in parts:
            limb = _limb(sk, kinds, top, end, (bend, f"{s}_{upper}", f"{s}_{lower}"), fixed, label)
            if isinstance(limb, str):
                problems.append(limb)
                continue
            limb[f"{s}_{'hand' if 'arm' in label else 'foot'}"] = limb.pop("end")
            chains.update({k: tuple(v) for k, v in limb.items()})
        foot = ends[f"{s}_foot"]
        toe = fixed.get(f"{s}_toe", _toe(sk, kinds, foot))
        chains[f"{s}_toe"] = () if toe is None else (toe,)
    if problems:
        raise RigError(f"{name}: not a humanoid skeleton msxfer can map: {'; '.join(problems)}; {HOW_TO_MAP}")
    return Roles(sk, _role_joints(chains, chest), chains)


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
