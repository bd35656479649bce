"""A clip re-expressed on another skeleton, world joint positions kept exactly: what the tests and
``benchmarks/rig_foreign.py`` feed the rig (real clips, re-expressed at run time, never stored).

``reexpress(motion, ...)`` returns the same movement written the way another exporter would: other
joint names, other joint axes (so another rest pose: an A-pose, or Bandai-Namco-like bones along
one axis), Z up, other units, an extra spine joint, a root joint above the hips. World positions
of the new file are ``scale * W @ p`` of the old, W the up-axis turn (``to_file``)."""
from __future__ import annotations



import numpy as np

from .. import rotations as rot
from ..motion import Motion, Skeleton

Z_UP = rot.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)  # +Y -> +Z
MIXAMO = {"Hips": "Hips", "LeftUpLeg": "LeftUpLeg", "LeftLeg": "LeftLeg", "LeftFoot": "LeftFoot",
          "LeftToeBase": "LeftToeBase", "Spine": "Spine1", "Spine1": "Spine2", "LowerBack": "Spine",
          "Neck": "Neck", "Neck1": "Neck1", "Head": "Head", "LeftShoulder": "LeftShoulder", "LeftArm": "LeftArm",
          "LeftForeArm": "LeftForeArm", "LeftHand": "LeftHand", "LHipJoint": "LeftHipJoint"}


def _renamed(name: str, style: str) -> str:
    if style == "mixamo":
        base = MIXAMO.get(name, MIXAMO.get(name.replace("Right", "Left"), name).replace("Left", "Right")
                          if "Right" in name or name.startswith("R") and name[1].isupper() else name)
        if name.startswith("R") and name[1].isupper() and "Right" not in name:
            base = "Right" + name[1:]
        return "mixamorig:" + base
    if style == "biped":  # Bip01 L Thigh ...
        side = "L " if "Left" in name or name.startswith("L") and name[1].isupper() else \
            "R " if "Right" in name or name.startswith("R") and name[1].isupper() else ""
        core = name.replace("Left", "").replace("Right", "")
        core = {"UpLeg": "Thigh", "Leg": "Calf", "ForeArm": "Forearm", "Arm": "UpperArm", "Shoulder": "Clavicle",
                "ToeBase": "Toe0", "Hips": "Pelvis"}.get(core, core)
        return f"Bip01 {side}{core}"
    return name


def reexpress(motion: Motion, names: str | None = None, axes: str | None = None, up: str = "Y",
              scale: float = 1.0, insert_spine: bool = False, root_above: bool = False, order: str | None = None,
              seed: int = 0) -> Motion:
    """``motion`` on another skeleton (see the module docstring). ``axes``: None, "apose" (arms
    turned 45 degrees down at rest) or "random" (every joint's axes turned at random)."""
    sk = motion.skeleton
    c = _joint_axes(sk, axes, seed)
    w = Z_UP if up == "Z" else np.array([1.0, 0.0, 0.0, 0.0])
    rots, offs = motion.rotations.copy(), sk.offsets * scale
    trans = motion.translations * scale
    for j, p in enumerate(sk.parents):
        left = w if p < 0 else rot.conjugate(c[p])
        rots[:, j] = rot.multiply(rot.multiply(left, motion.rotations[:, j]), c[j])
        offs[j] = rot.rotate(left, offs[j]) if p >= 0 else rot.rotate(w, offs[j])
        trans[:, j] = rot.rotate(left, trans[:, j]) if p >= 0 else rot.rotate(w, trans[:, j])
    channels = sk.channels if order is None else tuple(
        tuple(ch for ch in chans if "position" in ch) + tuple(f"{a}rotation" for a in order) for chans in sk.channels)
    out = Motion(Skeleton(tuple(_renamed(n, names) for n in sk.names) if names else sk.names, sk.parents.copy(), offs,
                          channels), rots, trans, motion.frame_time)
    if insert_spine:
        out = _insert_spine(out)
    if root_above:
        out = _root_above(out)
    return out


def to_file(p: np.ndarray, up: str = "Y", scale: float = 1.0) -> np.ndarray:
    """Positions ``(..., 3)`` of the original as the re-expressed file has them."""
    w = Z_UP if up == "Z" else np.array([1.0, 0.0, 0.0, 0.0])
    return scale * rot.rotate(np.broadcast_to(w, p.shape[:-1] + (4,)), p)


def _joint_axes(sk: Skeleton, axes: str | None, seed: int) -> np.ndarray:
    c = np.tile([1.0, 0.0, 0.0, 0.0], (sk.n_joints, 1))
    if axes == "random":
        rng = np.random.default_rng(seed)
        c = rot.normalize(rng.normal(size=(sk.n_joints, 4)))
    elif axes == "apose":
        for j, n in enumerate(sk.names):
            if n in ("LeftShoulder", "RightShoulder"):  # the arm's rest bone turns 45 degrees down
                sign = 1.0 if n.startswith("Left") else -1.0
                c[j] = rot.from_axis_angle(np.array([0.0, 0.0, 1.0]), sign * np.pi / 4)
    return c


def _insert_spine(m: Motion) -> Motion:
    """A joint halfway along the bone of the second spine joint (world positions unchanged)."""
    sk = m.skeleton
    k = next(j for j, n in enumerate(sk.names) if n.endswith("Spine1") or n.endswith("Spine2"))
    at = int(sk.parents[k])  # the new joint goes between ``at`` and ``k``
    return _with_joint(m, at, k, "SpineMid", half=True)


def _root_above(m: Motion) -> Motion:
    """A root joint carrying the hips' translation, the hips a child of it with zero offset."""
    return _with_joint(m, -1, 0, "Root", half=False)


def _with_joint(m: Motion, parent: int, child: int, name: str, half: bool) -> Motion:
    """``m`` with a joint ``name`` inserted between ``parent`` (-1: a new root) and ``child``."""
    sk, t, new = m.skeleton, m.n_frames, child
    shift = lambda j: j + (j >= new)  # noqa: E731  old index -> new index
    parents = [shift(int(p)) if p >= 0 else -1 for p in sk.parents]
    parents[child] = new
    parents = np.array(parents[:new] + [shift(parent) if parent >= 0 else -1] + parents[new:])
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (t, 1, 1))
    rots = np.concatenate([m.rotations[:, :new], ident, m.rotations[:, new:]], 1)
    trans = np.concatenate([m.translations[:, :new], np.zeros((t, 1, 3)), m.translations[:, new:]], 1)
    offs = np.concatenate([sk.offsets[:new], np.zeros((1, 3)), sk.offsets[new:]], 0)
    rot_only = tuple(ch for ch in sk.channels[child] if "rotation" in ch)
    ch = list(sk.channels[:new]) + [rot_only] + list(sk.channels[new:])
    c = new + 1  # the child's new index
    if half:  # the new joint sits halfway along the child's offset
        offs[new] = offs[c] = sk.offsets[child] / 2
        trans[:, new] = trans[:, c] = m.translations[:, child] / 2
    else:  # a new root takes the translation and the position channels; the hips sit at its origin
        trans[:, new], trans[:, c] = m.translations[:, child], 0.0
        offs[new], offs[c] = sk.offsets[child], 0.0
        ch[new], ch[c] = sk.channels[child], rot_only
    names = sk.names[:new] + (name,) + sk.names[new:]
    return Motion(Skeleton(names, parents, offs, tuple(ch)), rots, trans, m.frame_time)
