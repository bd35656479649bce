"""Random rigs: one seeded draw of everything an exporter may change while every joint's world position
stays, for the tests and ``benchmarks/rig_random.py`` (real clips, re-expressed at run time, never stored).

``random_rig(motion, seed)`` draws the rest pose, joint axes and rolls, names, a root above the hips, up
axis and facing, units and channel orders, and, with ``insert_remove``, joints inserted and removed.
Written for the Xia skeleton (the shipped checkpoint's): the renames, insertions and removals are keyed on
Xia's joint names and skip joints a skeleton lacks; the rest poses, axes, world turn, units and channels
apply to any.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .. import rotations as rot
from ..motion import Motion, Skeleton
from .reexpress import Z_UP, _with_joint

SCHEMES = ("original", "mixamo", "blender", "game", "unreal", "biped")
SCALES = (1.0, 0.01, 1 / 2.54, 100.0, 7.0, 0.07)
RESTS = ("T", "A", "natural")  # also "random": every joint's axes turned at random (the rest pose lies)
# joint axes: as the rest pose's world axes; rolled about each joint's bone at random; and, for the joints
# without a bone (no child, or every child at its origin: Xia's hips, chest, hands, head), turned at random
ROLLS = (None, "bones", "all")
NATURAL_DEGREES = 30.0  # the most a bone of a natural rest pose is turned from the data's
A_DEGREES = 45.0  # how far an A-pose's arms hang below the data's
TWISTS = {"upper_arm": ("Arm", "ForeArm"), "forearm": ("ForeArm", "Hand"), "thigh": ("UpLeg", "Leg")}
REMOVALS = ("fingers", "toes", "chest", "neck", "spine")
# drawn by ``random_rig`` unless fixed: the fingers and toes. A spine, neck or chest joint removed folds its
# turn into its children, where the reading finds it at another joint of the chain, not at its own: the
# same positions (to 0.01 body heights) give the model another input (a limit, docs/skeletons.md)
DRAWN_REMOVALS = ("fingers", "toes")
# what a removal folds away: the joint whose rotation goes into its children (exact when the children sit
# at its origin, as Xia's Spine1's do; else approximate: the data's Neck1 and Spine turn by at most 7 and 10
# degrees, which moves the joints below by at most 0.009 body heights on the Xia test split)
FOLDED = {"chest": "Spine1", "neck": "Neck1", "spine": "Spine"}
APPROXIMATE = ("neck", "spine")

# names by scheme, keyed by the Xia name without its side (``_key``); {S} L/R, {s} l/r, {Side} Left/Right.
# HipTrap is a zero-length hip joint named like a thigh; ArmTwist ... SpineExtra, Root the joints inserted.
_NAMES = {
    "original": dict(HipTrap="{Side}Hip", ArmTwist="{Side}ArmRoll", ForeArmTwist="{Side}ForeArmRoll",
                     UpLegTwist="{Side}UpLegRoll", SpineExtra="SpineMid", Root="Root"),
    "mixamo": dict(Hips="Hips", HipJoint="{Side}HipJoint", UpLeg="{Side}UpLeg", Leg="{Side}Leg", Foot="{Side}Foot",
                   ToeBase="{Side}ToeBase", LowerBack="Spine", Spine="Spine1", Spine1="Spine2", Neck="Neck",
                   Neck1="Neck1", Head="Head", Shoulder="{Side}Shoulder", Arm="{Side}Arm", ForeArm="{Side}ForeArm",
                   Hand="{Side}Hand", FingerBase="{Side}HandIndex1", HandIndex1="{Side}HandIndex2",
                   Thumb="{Side}HandThumb1", HipTrap="{Side}Hip", ArmTwist="{Side}ArmTwist",
                   ForeArmTwist="{Side}ForeArmTwist", UpLegTwist="{Side}UpLegTwist", SpineExtra="Spine3",
                   Root="Armature"),
    "blender": dict(Hips="hips", HipJoint="pelvis.{S}", UpLeg="thigh.{S}", Leg="shin.{S}", Foot="foot.{S}",
                    ToeBase="toe.{S}", LowerBack="spine", Spine="spine.001", Spine1="spine.002", Neck="neck",
                    Neck1="neck.001", Head="head", Shoulder="shoulder.{S}", Arm="upper_arm.{S}",
                    ForeArm="forearm.{S}", Hand="hand.{S}", FingerBase="palm.{S}", HandIndex1="f_index.01.{S}",
                    Thumb="thumb.01.{S}", HipTrap="hip.{S}", ArmTwist="upper_arm_twist.{S}",
                    ForeArmTwist="forearm_twist.{S}", UpLegTwist="thigh_twist.{S}", SpineExtra="spine.003",
                    Root="root"),
    "game": dict(Hips="Hips", HipJoint="Pelvis_{S}", UpLeg="UpperLeg_{S}", Leg="LowerLeg_{S}", Foot="Foot_{S}",
                 ToeBase="Toes_{S}", LowerBack="Spine", Spine="Chest", Spine1="UpperChest", Neck="Neck",
                 Neck1="Neck2", Head="Head", Shoulder="Shoulder_{S}", Arm="UpperArm_{S}", ForeArm="LowerArm_{S}",
                 Hand="Hand_{S}", FingerBase="Palm_{S}", HandIndex1="Index1_{S}", Thumb="Thumb1_{S}",
                 HipTrap="Hip_{S}", ArmTwist="UpperArmTwist_{S}", ForeArmTwist="LowerArmTwist_{S}",
                 UpLegTwist="UpperLegTwist_{S}", SpineExtra="Chest2", Root="Root"),
    "unreal": dict(Hips="pelvis", HipJoint="pelvis_{s}", UpLeg="thigh_{s}", Leg="calf_{s}", Foot="foot_{s}",
                   ToeBase="ball_{s}", LowerBack="spine_01", Spine="spine_02", Spine1="spine_03", Neck="neck_01",
                   Neck1="neck_02", Head="head", Shoulder="clavicle_{s}", Arm="upperarm_{s}", ForeArm="lowerarm_{s}",
                   Hand="hand_{s}", FingerBase="index_metacarpal_{s}", HandIndex1="index_01_{s}",
                   Thumb="thumb_01_{s}", HipTrap="hip_{s}", ArmTwist="upperarm_twist_01_{s}",
                   ForeArmTwist="lowerarm_twist_01_{s}", UpLegTwist="thigh_twist_01_{s}", SpineExtra="spine_04",
                   Root="root"),
    "biped": dict(Hips="Bip01 Pelvis", HipJoint="Bip01 {S} Pelvis", UpLeg="Bip01 {S} Thigh", Leg="Bip01 {S} Calf",
                  Foot="Bip01 {S} Foot", ToeBase="Bip01 {S} Toe0", LowerBack="Bip01 Spine", Spine="Bip01 Spine1",
                  Spine1="Bip01 Spine2", Neck="Bip01 Neck", Neck1="Bip01 Neck1", Head="Bip01 Head",
                  Shoulder="Bip01 {S} Clavicle", Arm="Bip01 {S} UpperArm", ForeArm="Bip01 {S} Forearm",
                  Hand="Bip01 {S} Hand", FingerBase="Bip01 {S} Finger1", HandIndex1="Bip01 {S} Finger11",
                  Thumb="Bip01 {S} Finger0", HipTrap="Bip01 {S} Hip", ArmTwist="Bip01 {S} UpArmTwist",
                  ForeArmTwist="Bip01 {S} ForeTwist", UpLegTwist="Bip01 {S} ThighTwist", SpineExtra="Bip01 Spine3",
                  Root="Bip01"),
}
_MIXAMO_PREFIXES = ("mixamorig:", "mixamorig1:", "mixamorig_")
DRAWS = ("rest", "rolls", "names", "prefix", "hip", "root", "root_turn", "up", "turned", "scale", "orders", "six",
         "twists", "leaf", "spine_joint", "remove")
# the draws that leave a clip as it is (but for the Euler order of its channels): ``fix=NATIVE | {...}``
# changes one thing at a time
NATIVE = dict(rest="T", rolls=None, names="original", hip=None, root=None, up="Y", turned=False, scale=1.0,
              orders="per file", six=False, twists=[], spine_joint=False, remove=[])


@dataclass(frozen=True)
class RigInfo:
    """What ``random_rig`` drew, and how to read the new file back onto the original.

    ``drawn``: the choices by name (``str(info)`` lists them in one line); ``index (J,)``: for each joint
    of the original, its index in the new file, -1 where it was removed; ``world`` (4,) and ``scale``:
    the new file's world positions are ``scale * world @ p`` of the original's (``to_original`` undoes
    it); ``deviation``: the largest distance, in body heights of the original's rest pose, of a kept
    joint from where the original has it (float error, or what an approximate removal moves)."""

    seed: int
    drawn: dict
    index: np.ndarray
    world: np.ndarray
    scale: float
    deviation: float

    @property
    def inserted(self) -> tuple[str, ...]:
        return tuple(self.drawn["inserted"])

    @property
    def removed(self) -> tuple[str, ...]:
        return tuple(self.drawn["removed"])

    @property
    def same_joints(self) -> bool:
        """The new file has the original's joints, no more, no fewer (renamed, re-axed, turned and
        scaled); a root joint above the hips does not count (it is part of the file's world)."""
        return not self.inserted and not self.removed

    @property
    def exact(self) -> bool:
        """Every kept joint's world position is the original's (to float error): no approximate removal."""
        return not any(r in APPROXIMATE for r in self.removed)

    def to_original(self, p: np.ndarray) -> np.ndarray:
        """Positions ``(..., 3)`` of the new file in the original's world and units."""
        p = np.asarray(p, dtype=float)
        return rot.rotate(np.broadcast_to(rot.conjugate(self.world), p.shape[:-1] + (4,)), p) / self.scale

    def read_back(self, positions: np.ndarray) -> np.ndarray:
        """World positions ``(T, J_new, 3)`` of the new file as the original's joints ``(T, J, 3)``, in
        its world and units; NaN for the joints removed."""
        out = np.full(positions.shape[:-2] + (len(self.index), 3), np.nan)
        kept = self.index >= 0
        out[..., kept, :] = self.to_original(positions[..., self.index[kept], :])
        return out

    def __str__(self) -> str:
        d = self.drawn
        parts = [f"seed {self.seed}", f"rest {d['rest']}",
                 {None: "no rolls", "bones": "rolls", "all": "rolls and random axes"}[d["rolls"]],
                 f"names {d['names']}" + (f" ({d['prefix']})" if d.get("prefix") else ""),
                 f"up {d['up']} forward {d['forward']}", f"scale {d['scale']:g}",
                 f"orders {d['orders']}" + (", 6 channels" if d["six"] else "")]
        if d["hip"]:
            parts.append(f"thigh-named hip joint ({d['hip']})")
        if d["root"]:
            parts.append(f"root at the {d['root']}" + (" carrying the world turn" if d["root_turn"] else ""))
        parts += [f"+{x}" for x in d["inserted"]] + [f"-{x}" for x in d["removed"]]
        return ", ".join(parts)


def random_rig(motion: Motion, seed: int, *, insert_remove: bool = True, rests: tuple[str, ...] = RESTS,
               fix: dict | None = None) -> tuple[Motion, RigInfo]:
    """``motion`` re-expressed on a rig drawn at random with ``numpy.random.default_rng(seed)``: every
    kept joint keeps its world position (``RigInfo.read_back``), everything else may change.

    Drawn: the rest pose (``rests``: "T" as the data has it, "A" with the arms 45 degrees down, "natural"
    with every bone turned by up to 30 degrees at random; "random" turns every joint's axes at random),
    the joint axes (``ROLLS``: as the rest pose's world axes, rolled about each joint's bone at random, or
    rolled and, for the joints without a bone, turned at random; the rest pose stays as drawn), the names
    (``SCHEMES``), a zero-length hip joint named like a thigh (Xia's LHipJoint renamed, or, with
    ``insert_remove``, one inserted above it), a root joint above the hips (at the origin, or on the floor
    below the hips; it may carry the world turn), up Y or Z and facing turned or not (a world turn), the
    units (``SCALES``), the Euler orders (one per file or per joint) and 6 channels on every joint or
    position channels on the root only. With ``insert_remove`` also: twist joints halfway along the upper
    arms, forearms or thighs (in the chain, or as a leaf beside it), an extra spine joint (positions kept
    exactly: identity local rotation, the child's offset split), and joints removed (``REMOVALS``: the
    fingers and thumbs, the toes; Xia's Spine1, whose children sit at its origin, exactly; Neck1 or Spine,
    folded into their child, approximately: ``RigInfo.exact``, ``RigInfo.deviation``).

    ``fix``: choices to impose instead of the draws (the other draws stay those of the seed), by the
    names of ``DRAWS``, e.g. ``fix=NATIVE | {"rest": "natural"}`` for a natural rest pose and nothing else."""
    rng = np.random.default_rng(seed)
    d: dict = {}
    d["rest"] = rests[int(rng.integers(len(rests)))]
    d["rolls"] = ROLLS[int(rng.integers(len(ROLLS)))]
    d["names"] = SCHEMES[int(rng.integers(len(SCHEMES)))]
    d["prefix"] = _MIXAMO_PREFIXES[int(rng.integers(3))]
    d["hip"] = [None, "rename"][int(rng.integers(2))]
    if rng.random() < 1 / 3 and insert_remove:  # drawn either way, so that a seed draws the same rest
        d["hip"] = "insert"
    d["root"] = [None, "origin", "floor"][int(rng.integers(3))]
    d["root_turn"] = bool(rng.random() < 0.5)
    d["up"] = "YZ"[int(rng.integers(2))]
    d["turned"] = bool(rng.random() < 0.5)
    d["scale"] = SCALES[int(rng.integers(len(SCALES)))]
    d["orders"] = ["per file", "per joint"][int(rng.integers(2))]
    d["six"] = bool(rng.random() < 0.3)
    d["twists"] = [t for t in TWISTS if rng.random() < 0.25]
    d["leaf"] = bool(rng.random() < 0.5)
    d["spine_joint"] = bool(rng.random() < 0.3)
    d["remove"] = [r for r in DRAWN_REMOVALS if rng.random() < 0.2]
    if not insert_remove:
        d["twists"], d["spine_joint"], d["remove"] = [], False, []
    unknown = set(fix or {}) - set(DRAWS)
    if unknown:
        raise ValueError(f"unknown draws {sorted(unknown)}; they are {', '.join(DRAWS)}")
    d.update(fix or {})
    d["twists"], d["remove"] = list(d["twists"]), list(d["remove"])
    d["prefix"] = d["prefix"] if d["names"] == "mixamo" else None
    d["root_turn"] = bool(d["root"] and d["root_turn"])
    d["forward"] = ("-Z" if d["turned"] else "+Z") if d["up"] == "Y" else ("+Y" if d["turned"] else "-Y")

    m, origin = motion, np.arange(motion.skeleton.n_joints)
    d["removed"] = []
    for r in d["remove"]:
        m, origin, done = _remove(m, origin, r)
        if done:
            d["removed"].append(r)
    d["inserted"] = []
    if d["hip"] == "insert":
        for side in "LR":
            m, origin, done = _insert_named(m, origin, f"{side}HipJoint", f"{side}HipTrap", 0.0)
        d["inserted"] += ["hip joint"] if done else []
    elif d["hip"] == "rename":
        m = _rename(m, {"LHipJoint": "LHipTrap", "RHipJoint": "RHipTrap"})
    for t in d["twists"]:
        top, below = TWISTS[t]
        key = {"upper_arm": "ArmTwist", "forearm": "ForeArmTwist", "thigh": "UpLegTwist"}[t]
        done = False
        for side in ("Left", "Right"):
            if d["leaf"]:
                m, origin, ok = _add_leaf(m, origin, side + top, side + below, side + key)
            else:
                m, origin, ok = _insert_named(m, origin, side + below, side + key, 0.5)
            done = done or ok
        d["inserted"] += [f"{t} twist ({'leaf' if d['leaf'] else 'in the chain'})"] if done else []
    if d["spine_joint"]:
        below = next((n for n in ("Spine1", "Spine") if n in m.skeleton.names), None)
        if below is not None:
            m, origin, _ = _insert_named(m, origin, below, "SpineExtra", 0.5)
            d["inserted"].append("spine joint")

    w = Z_UP if d["up"] == "Z" else np.array([1.0, 0.0, 0.0, 0.0])
    if d["turned"]:
        w = rot.multiply(w, rot.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.pi))
    c = _rest_axes(m.skeleton, d["rest"], d["rolls"], rng)
    m = _axes_changed(m, c, w, d["scale"])
    if d["root"]:
        m, origin = _root_joint(m, origin, d["root"], w if d["root_turn"] else np.array([1.0, 0.0, 0.0, 0.0]), w)
    m = _with_channels(m, d["orders"], d["six"], d["root"] is not None, rng)
    m = _rename(m, _scheme_names(m.skeleton.names, d["names"], d["prefix"]))
    m, origin = _preorder(m, origin)
    index = np.full(motion.skeleton.n_joints, -1)
    index[origin[origin >= 0]] = np.flatnonzero(origin >= 0)
    info = RigInfo(int(seed), d, index, w, float(d["scale"]), 0.0)
    return m, replace(info, deviation=deviation(motion, m, info))


def deviation(original: Motion, new: Motion, info: RigInfo) -> float:
    """The largest distance of a kept joint of ``new`` (read back) from the original's, in body heights
    (the original's rest height) over every frame."""
    from ..motion import skeleton_height, world_positions

    back = info.read_back(world_positions(new))
    kept = info.index >= 0
    diff = np.linalg.norm(back[:, kept] - world_positions(original)[:, kept], axis=-1)
    return float(diff.max(initial=0.0)) / skeleton_height(original.skeleton)


def _key(name: str) -> tuple[str, str]:
    """A Xia name as (side "L"/"R"/"", the name without it): ``LeftUpLeg`` -> ("L", "UpLeg")."""
    for side, word in (("L", "Left"), ("R", "Right")):
        if name.startswith(word):
            return side, name[len(word):]
    if len(name) > 1 and name[0] in "LR" and name[1].isupper():
        return name[0], name[1:]
    return "", name


def _scheme_names(names: tuple[str, ...], scheme: str, prefix: str | None) -> dict[str, str]:
    """Old name -> new name for every joint (names the scheme does not know keep theirs, prefixed as the
    scheme prefixes them)."""
    table, out = _NAMES[scheme], {}
    for n in names:
        side, key = _key(n)
        if key in table:
            new = table[key].format(S=side, s=side.lower(), Side={"L": "Left", "R": "Right", "": ""}[side])
        else:
            new = n if scheme != "biped" else f"Bip01 {n}"
        out[n] = (prefix + new) if prefix and not (key == "Root" and key in table) else new
    if len(set(out.values())) != len(out):
        raise ValueError(f"names of scheme {scheme} collide: {sorted(out.values())}")
    return out


def _rename(m: Motion, names: dict[str, str]) -> Motion:
    sk = m.skeleton
    return Motion(Skeleton(tuple(names.get(n, n) for n in sk.names), sk.parents.copy(), sk.offsets.copy(),
                           sk.channels), m.rotations, m.translations, m.frame_time)


def _children(parents: np.ndarray, j: int) -> list[int]:
    return [int(k) for k in np.flatnonzero(parents == j)]


def _rest_axes(sk: Skeleton, rest: str, rolls: str | None, rng: np.random.Generator) -> np.ndarray:
    """Each joint's axis change ``c (J, 4)`` (``reexpress``: the offsets of joint j's children turn by
    ``conj(c[j])``, so the rest pose's bones below j turn by it). ``conj(c[j]) = D[j] roll[j]``: D the turn
    of the bones below j that gives the rest pose (identity for T; the arms 45 degrees down for A; a random
    turn of up to 30 degrees for a natural pose), roll a turn about j's bone (its children's offsets, when
    they point one way) that leaves the rest pose as it is (``rolls`` "bones" or "all"); a joint whose
    children sit at its origin (or that has none) may have any axes (``rolls`` "all")."""
    n = sk.n_joints
    ident = np.array([1.0, 0.0, 0.0, 0.0])
    if rest == "random":
        return rot.normalize(rng.normal(size=(n, 4)))
    turn = np.tile(ident, (n, 1))
    if rest == "natural":
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        turn = rot.from_axis_angle(axis, np.radians(rng.uniform(0.0, NATURAL_DEGREES, n)))
    elif rest == "A":
        for top in ("LeftArm", "RightArm"):
            if top not in sk.names:
                continue
            j = sk.index(top)
            bone = next((sk.offsets[k] for k in _children(sk.parents, j) if np.linalg.norm(sk.offsets[k]) > 0), None)
            if bone is None:
                continue
            axis = np.cross(bone, [0.0, -1.0, 0.0])
            a = rot.from_axis_angle(axis / np.linalg.norm(axis), np.radians(A_DEGREES))
            for k in _subtree(sk.parents, j):
                turn[k] = a
    c = rot.conjugate(turn)
    if not rolls:
        return c
    free = rot.normalize(rng.normal(size=(n, 4)))
    angle = rng.uniform(-np.pi, np.pi, n)
    for j in range(n):
        bones = [sk.offsets[k] / np.linalg.norm(sk.offsets[k]) for k in _children(sk.parents, j)
                 if np.linalg.norm(sk.offsets[k]) > 1e-9]
        if not bones:
            c[j] = free[j] if rolls == "all" else c[j]
        elif all(np.dot(b, bones[0]) > 1.0 - 1e-12 for b in bones):
            c[j] = rot.conjugate(rot.multiply(turn[j], rot.from_axis_angle(bones[0], angle[j])))
    return c


def _subtree(parents: np.ndarray, j: int) -> list[int]:
    out, todo = [], [j]
    while todo:
        k = todo.pop()
        out.append(k)
        todo += _children(parents, k)
    return sorted(out)


def _axes_changed(m: Motion, c: np.ndarray, w: np.ndarray, scale: float) -> Motion:
    """``m`` with joint axes changed by ``c``, its world turned by ``w`` and scaled (as ``reexpress``)."""
    sk = m.skeleton
    rots, offs, trans = np.empty_like(m.rotations), np.empty_like(sk.offsets), np.empty_like(m.translations)
    for j, p in enumerate(sk.parents):
        left = w if p < 0 else rot.conjugate(c[p])
        rots[:, j] = rot.multiply(rot.multiply(left, m.rotations[:, j]), c[j])
        offs[j] = rot.rotate(left, sk.offsets[j]) * scale
        trans[:, j] = rot.rotate(left, m.translations[:, j]) * scale
    return Motion(Skeleton(sk.names, sk.parents.copy(), offs, sk.channels), rots, trans, m.frame_time)


def _drop(m: Motion, origin: np.ndarray, gone: set[int]) -> tuple[Motion, np.ndarray]:
    """``m`` without the joints ``gone`` (each with its subtree gone too)."""
    sk = m.skeleton
    keep = np.array([j for j in range(sk.n_joints) if j not in gone])
    new = np.full(sk.n_joints, -1)
    new[keep] = np.arange(len(keep))
    parents = np.array([new[p] if p >= 0 else -1 for p in sk.parents[keep]])
    out = Motion(Skeleton(tuple(sk.names[j] for j in keep), parents, sk.offsets[keep].copy(),
                          tuple(sk.channels[j] for j in keep)),
                 m.rotations[:, keep].copy(), m.translations[:, keep].copy(), m.frame_time)
    return out, origin[keep]


def _remove(m: Motion, origin: np.ndarray, what: str) -> tuple[Motion, np.ndarray, bool]:
    """One of ``REMOVALS``; the last value says whether the skeleton had the joints to remove."""
    sk = m.skeleton
    if what in ("fingers", "toes"):
        tops = ("LeftHand", "RightHand") if what == "fingers" else ("LeftFoot", "RightFoot")
        gone = {k for t in tops if t in sk.names for c in _children(sk.parents, sk.index(t))
                for k in _subtree(sk.parents, c)}
        return (*_drop(m, origin, gone), bool(gone)) if gone else (m, origin, False)
    name = FOLDED[what]
    if name not in sk.names or not _children(sk.parents, sk.index(name)):
        return m, origin, False
    r = sk.index(name)
    parents, offs = sk.parents.copy(), sk.offsets.copy()
    rots, trans = m.rotations.copy(), m.translations.copy()
    for k in _children(sk.parents, r):  # k takes r's rotation and offset: r q_k, t_r + t_k (t_r + q_r t_k held still)
        parents[k] = sk.parents[r]
        rots[:, k] = rot.multiply(m.rotations[:, r], m.rotations[:, k])
        offs[k] = sk.offsets[r] + sk.offsets[k]
        trans[:, k] = m.translations[:, r] + m.translations[:, k] if "Xposition" in sk.channels[k] else offs[k]
    folded = Motion(Skeleton(sk.names, parents, offs, sk.channels), rots, trans, m.frame_time)
    return (*_drop(folded, origin, {r}), True)


def _insert_named(m: Motion, origin: np.ndarray, child: str, name: str, fraction: float
                  ) -> tuple[Motion, np.ndarray, bool]:
    """A joint ``name`` between ``child`` and its parent, ``fraction`` of the way along the child's offset,
    with identity local rotation (the child keeps the rest of its offset: positions unchanged)."""
    sk = m.skeleton
    if child not in sk.names or sk.parents[sk.index(child)] < 0:
        return m, origin, False
    k = sk.index(child)
    parents = np.append(sk.parents, sk.parents[k])
    new = sk.n_joints
    parents[k] = new
    offs = np.concatenate([sk.offsets, sk.offsets[k:k + 1] * fraction])
    offs[k] = sk.offsets[k] * (1.0 - fraction) if fraction else sk.offsets[k]
    trans = np.concatenate([m.translations, m.translations[:, k:k + 1] * fraction], 1)
    if fraction:
        trans[:, k] = m.translations[:, k] * (1.0 - fraction)
    ident = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (m.n_frames, 1, 4))
    rots = np.concatenate([m.rotations, ident], 1)
    chans = sk.channels + (tuple(ch for ch in sk.channels[k] if "rotation" in ch) or ROTATIONS_ONLY,)
    out = Motion(Skeleton(sk.names + (name,), parents, offs, chans), rots, trans, m.frame_time)
    return out, np.append(origin, -1), True


ROTATIONS_ONLY = ("Zrotation", "Yrotation", "Xrotation")


def _add_leaf(m: Motion, origin: np.ndarray, parent: str, along: str, name: str) -> tuple[Motion, np.ndarray, bool]:
    """A leaf joint ``name`` below ``parent``, halfway along the bone to ``along`` (a twist bone beside the
    chain, as Unreal's and Biped's are), with identity local rotation."""
    sk = m.skeleton
    if parent not in sk.names or along not in sk.names:
        return m, origin, False
    p, k = sk.index(parent), sk.index(along)
    parents = np.append(sk.parents, p)
    offs = np.concatenate([sk.offsets, sk.offsets[k:k + 1] / 2])
    trans = np.concatenate([m.translations, np.broadcast_to(offs[-1], (m.n_frames, 1, 3))], 1)
    rots = np.concatenate([m.rotations, np.broadcast_to([1.0, 0.0, 0.0, 0.0], (m.n_frames, 1, 4))], 1)
    out = Motion(Skeleton(sk.names + (name,), parents, offs, sk.channels + (ROTATIONS_ONLY,)), rots, trans,
                 m.frame_time)
    return out, np.append(origin, -1), True


def _root_joint(m: Motion, origin: np.ndarray, where: str, turn: np.ndarray, w: np.ndarray
                ) -> tuple[Motion, np.ndarray]:
    """A root joint above the hips with rotation ``turn`` (constant), at the world origin or on the floor
    below the hips (the floor: through the origin, across the world's up ``w`` +Y); the hips then carry the
    rest of their translation in position channels."""
    sk, t = m.skeleton, m.n_frames
    hips_pos = m.translations[:, 0]
    up = rot.rotate(w, np.array([0.0, 1.0, 0.0]))
    root_pos = np.zeros_like(hips_pos) if where == "origin" else hips_pos - (hips_pos @ up)[:, None] * up
    inv = np.broadcast_to(rot.conjugate(turn), (t, 4))
    hips_rot = rot.multiply(inv, m.rotations[:, 0])
    hips_trans = rot.rotate(inv, hips_pos - root_pos)
    rots = np.concatenate([np.broadcast_to(turn, (t, 1, 4)), hips_rot[:, None], m.rotations[:, 1:]], 1)
    trans = np.concatenate([root_pos[:, None], hips_trans[:, None], m.translations[:, 1:]], 1)
    offs = np.concatenate([root_pos[:1], hips_trans[:1], sk.offsets[1:]])
    parents = np.concatenate([[-1, 0], sk.parents[1:] + 1])
    out = Motion(Skeleton(("Root",) + sk.names, parents, offs, (sk.channels[0],) + sk.channels),
                 rots.copy(), trans.copy(), m.frame_time)
    return out, np.concatenate([[-1], origin])


def _with_channels(m: Motion, orders: str, six: bool, root_above: bool, rng: np.random.Generator) -> Motion:
    """Euler orders drawn one per file or one per joint; position channels on the root (and the hips
    below a root joint), or with ``six`` on every joint (Bandai-Namco's files)."""
    sk = m.skeleton
    n = sk.n_joints
    pick = rng.integers(len(rot.EULER_ORDERS), size=n if orders == "per joint" else 1)
    chans = []
    for j in range(n):
        order = rot.EULER_ORDERS[int(pick[j % len(pick)])]
        pos = j == 0 or (root_above and j == 1) or six
        chans.append((POSITIONS if pos else ()) + tuple(f"{a}rotation" for a in order))
    trans = m.translations.copy()
    for j in range(n):  # a joint without position channels sits at its offset
        if "Xposition" not in chans[j]:
            trans[:, j] = sk.offsets[j]
    return Motion(Skeleton(sk.names, sk.parents.copy(), sk.offsets.copy(), tuple(chans)), m.rotations.copy(), trans,
                  m.frame_time)


POSITIONS = ("Xposition", "Yposition", "Zposition")


def _preorder(m: Motion, origin: np.ndarray) -> tuple[Motion, np.ndarray]:
    """The joints in the order a BVH file lists them (depth first, children in index order), so that the
    file read back has them in this order."""
    sk = m.skeleton
    order, todo = [], [int(j) for j in np.flatnonzero(sk.parents < 0)][::-1]
    while todo:
        j = todo.pop()
        order.append(j)
        todo += _children(sk.parents, j)[::-1]
    order = np.array(order)
    new = np.empty(sk.n_joints, dtype=int)
    new[order] = np.arange(len(order))
    parents = np.array([new[p] if p >= 0 else -1 for p in sk.parents[order]])
    out = Motion(Skeleton(tuple(sk.names[j] for j in order), parents, sk.offsets[order].copy(),
                          tuple(sk.channels[j] for j in order)),
                 m.rotations[:, order].copy(), m.translations[:, order].copy(), m.frame_time)
    return out, origin[order]
