"""Joint names: namespace prefixes, side markers and synonyms, reduced to a *kind* and a side.

``parse("mixamorig:LeftUpLeg") == ("upper_leg", "left")``, ``parse("Bip01_R_Calf") ==
("lower_leg", "right")``, ``parse("lThigh")``, ``parse("UpperArm_L")``, ``parse("foot.R")`` ...
A kind is a guess from the name alone; ``roles`` checks it against the hierarchy.
"""
from __future__ import annotations

import functools
import re

# exporter prefixes: a namespace up to a colon, 3ds Max Biped, Character Creator, rig layers
_PREFIX = re.compile(r"^(?:.*:|bip0*1[\s_]*|cc_base_|def_|org_|mch_|bn_|joint_|character\d*_|mixamorig\d*_?)",
                     re.IGNORECASE)
_SEP = r"[\s_.\-]"

# normalised base word (lower case, no separators, no trailing digits) -> kind
SYNONYMS: dict[str, str] = {
    **dict.fromkeys(("hips", "hip", "pelvis", "root", "cog"), "hips"),
    **dict.fromkeys(("spine", "abdomen", "abdomen2", "ab", "chest", "upperchest", "torso", "back",
                     "lowerback", "upperback", "waist", "spinelower", "spineupper", "chestupper"), "spine"),
    **dict.fromkeys(("neck", "necklower", "neckupper"), "neck"),
    "head": "head",
    **dict.fromkeys(("clavicle", "collar", "collarbone"), "shoulder"),
    **dict.fromkeys(("arm", "uparm", "upperarm", "shldr", "bicep"), "upper_arm"),
    **dict.fromkeys(("forearm", "lowerarm", "lowarm", "elbow"), "forearm"),
    **dict.fromkeys(("hand", "wrist"), "hand"),
    **dict.fromkeys(("thigh", "upleg", "upperleg", "femur"), "upper_leg"),
    **dict.fromkeys(("shin", "calf", "lowerleg", "lowleg", "knee", "leg", "tibia"), "lower_leg"),
    **dict.fromkeys(("foot", "ankle"), "foot"),
    **dict.fromkeys(("toe", "toes", "toebase", "forefoot", "ball"), "toe"),
}
# words that only tell a side marker apart from the start of a word ("rthumb" is the right thumb)
_OTHER_WORDS = ("shoulder", "thumb", "finger", "index", "middle", "ring", "pinky", "buttock", "eye", "ear",
                "hipjoint", "handindex", "fingers", "metacarpal", "twist", "roll")
TWIST_WORDS = ("twist", "roll", "bend", "share")


def strip_prefix(name: str) -> str:
    """``name`` without exporter namespaces (``mixamorig:``, ``Bip01 ``, ``CC_Base_``, ...)."""
    out = _PREFIX.sub("", name.strip())
    return out or name


def _known(word: str) -> bool:
    w = base_word(word)
    return bool(w) and (w in SYNONYMS or any(w.startswith(o) for o in _OTHER_WORDS))


def split_side(name: str) -> tuple[str, str | None]:
    """``(rest, side)`` with side "left", "right" or None, for the markers Left/Right, L/R with a
    separator (``_l``, ``.R``, ``L_``), a capital L/R before a capital (``LThumb``), and DAZ's
    lower-case ``lThigh``/``rhand`` (when the rest is a body word)."""
    for side in ("left", "right"):
        m = re.search(side, name, re.IGNORECASE)
        if m:
            return (name[:m.start()] + name[m.end():]).strip("_.- "), side
    side_of = {"l": "left", "r": "right"}
    m = (re.match(rf"^([lLrR]){_SEP}+(.+)$", name) or re.match(r"^([LR])([A-Z].*)$", name)
         or re.match(r"^([lr])([A-Z].*)$", name))
    if m:
        return m.group(2), side_of[m.group(1).lower()]
    m = re.match(rf"^(.+?){_SEP}+([lLrR])(?:{_SEP}+.*)?$", name)
    if m:
        return m.group(1), side_of[m.group(2).lower()]
    m = re.match(r"^([lr])(.+)$", name)
    if m and _known(m.group(2)):
        return m.group(2), side_of[m.group(1)]
    return name, None


def base_word(name: str) -> str:
    """Lower case, separators and trailing digits dropped: ``"Spine_01"`` -> ``"spine"``."""
    return re.sub(r"\d+$", "", re.sub(_SEP, "", name.lower()))


@functools.lru_cache(maxsize=4096)
def parse(name: str) -> tuple[str | None, str | None]:
    """``(kind, side)`` of a joint name; kind is one of ``SYNONYMS``' values or None."""
    rest, side = split_side(strip_prefix(name))
    word = base_word(rest)
    if any(t in word for t in TWIST_WORDS):
        return None, side
    kind = SYNONYMS.get(word)
    if kind == "hips" and side is not None:  # Biovision's LeftHip is the thigh; pelvis.L a hip bone
        kind = "upper_leg" if word == "hip" else None
    if kind in ("spine", "neck", "head") and side is not None:
        kind = None
    return kind, side
