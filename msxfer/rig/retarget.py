"""Retargeting onto a checkpoint's skeleton and back.

Onto: every checkpoint joint with a role takes the world orientation of the file's joint of that
role (``bone_frames`` matched, so rest poses, joint axes, up axes and units may differ; twist is
kept since whole orientations are matched); a chain of another length (three spine joints for two)
is interpolated along its length; joints the file lacks take the checkpoint's training mean local
rotation. The trajectory is scaled by the ratio of leg lengths.

Back: the model's change of each joint's world orientation, ``D = G_out G_in^-1``, is applied to the
file joint of that role (an extra spine joint takes its share of the chain's change); every other
joint keeps its local rotation. Translations (root path, bone lengths) are never touched, so
``back(c, m, m)`` is ``c`` and strength 0 is the identity.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .. import rotations as rot
from ..motion import Motion, Skeleton, _levels, forward_kinematics
from .axes import Axes, find_axes, rest_positions, world_axes
from .frames import bone_frames, reference_pose
from .roles import CHAINS, RigError, Roles, find_roles

_IDENT = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass
class Rig:
    """How one file skeleton maps onto a checkpoint's. ``u (4,)`` turns file axes into the
    checkpoint's; ``scale`` file units -> checkpoint units; ``frames_f``/``frames_c``: per chain
    joint its bone frame in joint coordinates (file) and world rest coordinates (checkpoint);
    ``fill (Jc, 4)``: local rotations for checkpoint joints the file lacks."""

    roles: Roles
    ck_roles: Roles
    axes: Axes
    ck_axes: Axes
    u: np.ndarray
    scale: float
    frames_f: dict[int, np.ndarray]
    frames_c: dict[int, np.ndarray]
    fill: np.ndarray
    reference: str
    up: np.ndarray  # (3,) the file's world up axis (``axes.world_axes``)
    ck_skeleton: Skeleton
    untwist: tuple[int, ...] = ()  # checkpoint joints given the training data's twist (``untwist_forearms``)

    @property
    def skeleton(self) -> Skeleton:
        return self.roles.skeleton

    def onto(self, motion: Motion) -> Motion:
        """``motion`` (on the file's skeleton) on the checkpoint's skeleton."""
        hips = self.roles.joints["hips"]
        g_f = world_rotations(motion.rotations, self.skeleton.parents, self._needed())
        u = np.broadcast_to(self.u, g_f.shape[:1] + (4,))
        bones = {j: rot.multiply(g_f[:, j], q) for j, q in self.frames_f.items()}  # (T, 4) posed frames
        target = {}
        for chain, _, kind, _ in CHAINS:
            c_joints, f_joints = self.ck_roles.chains[chain], self.roles.chains[chain]
            if not c_joints or not f_joints:
                continue
            base = _base(self.roles, chain, bones)
            for c, frame in zip(c_joints, _along(f_joints, bones, base, len(c_joints), kind)):
                target[c] = rot.multiply(rot.multiply(u, frame), rot.conjugate(self.frames_c[c]))
        ck_sk = self.ck_skeleton
        for j in self.untwist:
            target[j] = self._with_training_twist(target, j)
        rotations = _locals(ck_sk, target, self.fill, motion.n_frames)
        trans = np.tile(ck_sk.offsets, (motion.n_frames, 1, 1))
        # the file's origin is its floor, as the training data's is
        trans[:, 0] = self.scale * rot.rotate(u, forward_kinematics(motion, [hips])[1][:, hips])
        return Motion(ck_sk, rotations, trans, motion.frame_time)

    def _twist_axis(self, j: int) -> np.ndarray:
        """``(3,)`` the bone axis of checkpoint joint ``j`` in its own frame (toward its child)."""
        sk = self.ck_skeleton
        child = next(c for c in range(sk.n_joints) if sk.parents[c] == j)
        return sk.offsets[child] / np.linalg.norm(sk.offsets[child])

    def _with_training_twist(self, target: dict[int, np.ndarray], j: int) -> np.ndarray:
        """World rotation ``(T, 4)`` of checkpoint joint ``j`` whose local rotation keeps its swing
        (where the bone points) and takes the training mean's twist about the bone."""
        parent = target[int(self.ck_skeleton.parents[j])]
        local = rot.multiply(rot.conjugate(parent), target[j])
        axis = self._twist_axis(j)
        swing = rot.multiply(local, rot.conjugate(twist_about(local, axis)))
        return rot.multiply(parent, rot.multiply(swing, twist_about(self.fill[j], axis)))

    def _needed(self) -> np.ndarray:
        """``(J,)`` bool: the chain joints and their ancestors (not the fingers and face)."""
        need = np.zeros(self.skeleton.n_joints, dtype=bool)
        for j in self.frames_f:
            while j >= 0 and not need[j]:
                need[j] = True
                j = int(self.skeleton.parents[j])
        return need

    def back(self, content: Motion, ck_in: Motion, ck_out: Motion) -> Motion:
        """``content`` with the change from ``ck_in`` to ``ck_out`` (both on the checkpoint's skeleton,
        frame by frame) applied to its own joints."""
        parents_c = self.ck_skeleton.parents
        d_c = rot.multiply(world_rotations(ck_out.rotations, parents_c),
                           rot.conjugate(world_rotations(ck_in.rotations, parents_c)))  # (T, Jc, 4) world change
        d_c = np.concatenate([d_c[..., :1], d_c[..., 1:] @ rot.to_matrix(self.u)], axis=-1)  # u^-1 d u: file axes
        deltas = self._file_deltas(d_c)  # (T, 4) world change per file chain joint
        sk = self.skeleton
        need = self._needed()  # joints below no chain joint keep their local rotation: nothing to do
        g_f = world_rotations(content.rotations, sk.parents, need)
        chain = np.array(sorted(deltas), dtype=np.int64)
        # chains are unbroken paths from the hips, so the other joints a chain needs are the hips'
        # ancestors (a root above them), whose world rotation does not change
        new_world = g_f.copy()
        new_world[:, chain] = rot.multiply(np.stack([deltas[j] for j in chain], axis=1), g_f[:, chain])
        out = content.rotations.copy()
        parents = sk.parents[chain]
        local = rot.multiply(rot.conjugate(new_world[:, np.maximum(parents, 0)]), new_world[:, chain])
        out[:, chain] = rot.normalize(np.where((parents < 0)[:, None], new_world[:, chain], local))
        return content.copy(rotations=out)

    def facing(self, motion: Motion) -> np.ndarray:
        """The file's heading ``(T, 4)``: the twist about its up axis of its hips' orientation, read
        as the checkpoint reads its own hips (so ``back`` keeps it exactly, as the model keeps the
        checkpoint's)."""
        hips = self.roles.joints["hips"]
        g = forward_kinematics(motion, [hips])[0][:, hips]
        m = rot.multiply(rot.multiply(self.frames_f[hips], rot.conjugate(self.frames_c[self.ck_roles.joints["hips"]])),
                         self.u)
        q = rot.multiply(g, m)
        twist = np.concatenate([q[:, :1], (q[:, 1:] @ self.up)[:, None] * self.up], axis=-1)
        return rot.normalize(twist * np.where(twist[:, :1] < 0, -1.0, 1.0))

    def _file_deltas(self, d_c: np.ndarray) -> dict[int, np.ndarray]:
        """World change ``(T, 4)`` per file chain joint, from the checkpoint's ``d_c (T, Jc, 4)``."""
        out: dict[int, np.ndarray] = {}
        for chain, prev, kind, _ in CHAINS:
            c_joints, f_joints = self.ck_roles.chains[chain], self.roles.chains[chain]
            if not c_joints or not f_joints:
                continue
            c_deltas = {c: d_c[:, c] for c in c_joints}
            base_c = _base(self.ck_roles, chain, c_deltas | {j: d_c[:, j] for j in range(d_c.shape[1])})
            for f, d in zip(f_joints, _along(c_joints, c_deltas, base_c, len(f_joints), kind)):
                out[f] = d
        return out


def world_rotations(rotations: np.ndarray, parents: np.ndarray, need: np.ndarray | None = None) -> np.ndarray:
    """World rotations ``(T, J, 4)`` of local ``rotations (T, J, 4)`` (parents before children);
    with ``need (J,)`` bool, of those joints only (the others are left unset)."""
    world = np.empty_like(rotations)
    for level in _levels(tuple(int(p) for p in parents)):  # one product per depth (the same bits)
        js = level if need is None else level[need[level]]
        if not len(js):
            continue
        ps = parents[js]
        if ps[0] < 0:  # the roots
            world[:, js] = rotations[:, js]
        else:
            world[:, js] = rot.multiply(world[:, ps], rotations[:, js])
    return world


def _base(roles: Roles, chain: str, values: dict[int, np.ndarray]) -> np.ndarray | None:
    """The value at the joint a chain hangs from (the hips for the spine), if it has one."""
    joints = roles.chains[chain]
    return values.get(int(roles.skeleton.parents[joints[0]])) if joints else None


def _along(src: tuple[int, ...], values: dict[int, np.ndarray], base: np.ndarray | None, m: int,
           kind: str) -> list[np.ndarray]:
    """``m`` rotations ``(T, 4)`` spread along a chain of ``n = len(src)`` joints with ``values``.

    A limb segment gives its first joint's value to all ``m``. A bend chain is read at the tops
    of ``m`` equal parts: the k-th at ``(k + 1) n / m`` joints from its base, slerped between the
    joints on either side (the base being the joint the chain hangs from); equal lengths map one
    to one, exactly."""
    if kind == "segment":
        return [values[src[0]]] * m
    n = len(src)
    out = []
    for k in range(m):
        num = (k + 1) * n  # position along the chain, in units of 1/m joints
        hi = -(-num // m)
        w = (num - (hi - 1) * m) / m
        lo_value = values[src[hi - 2]] if hi >= 2 else base
        if w >= 1.0 or lo_value is None:
            out.append(values[src[hi - 1]])
        else:
            out.append(rot.slerp(lo_value, values[src[hi - 1]], np.full(lo_value.shape[:-1], w)))
    return out


def _locals(sk: Skeleton, target: dict[int, np.ndarray], fill: np.ndarray, t: int) -> np.ndarray:
    """Local rotations ``(T, J, 4)`` giving the joints in ``target`` those world rotations and the
    others the local rotations ``fill (J, 4)``."""
    world = np.empty((t, sk.n_joints, 4))
    local = np.empty_like(world)
    for level in _levels(tuple(int(p) for p in sk.parents)):  # one product per depth (the same bits)
        given = np.array([j in target for j in level], dtype=bool)
        mine, rest = level[given], level[~given]
        if len(mine):
            world[:, mine] = np.stack([target[int(j)] for j in mine], axis=1)
            ps = sk.parents[mine]
            local[:, mine] = world[:, mine] if ps[0] < 0 else rot.multiply(rot.conjugate(world[:, ps]), world[:, mine])
        if len(rest):
            local[:, rest] = fill[rest]
            ps = sk.parents[rest]
            world[:, rest] = local[:, rest] if ps[0] < 0 else rot.multiply(world[:, ps], local[:, rest])
    return rot.normalize(local)


def is_native(motion: Motion, ck_sk: Skeleton, degrees: float = 1.0) -> bool:
    """On the checkpoint's own skeleton: same joints and hierarchy, every bone pointing the same
    way at rest (lengths may differ) and +Y up, so the model reads the file as it is."""
    sk = motion.skeleton
    if not sk.same_topology(ck_sk) or not _same_bones(sk, ck_sk, degrees):
        return False
    found = _rest_roles(*skeleton_key(sk))
    if found is None:  # a checkpoint trained on a skeleton with no roles: its own files as they are
        return True
    up, _ = world_axes(motion, *found)
    return bool(up[1] == 1.0)


@functools.lru_cache(maxsize=64)
def _rest_roles(names: tuple[str, ...], parents: bytes, offsets: bytes) -> tuple[Roles, Axes] | None:
    """Roles and rest-pose axes of a skeleton (names, hierarchy and offsets only), or None when it
    has no roles: computed once per skeleton, as a folder of one rig's takes asks again and again."""
    sk = _from_key(names, parents, offsets)
    try:
        roles = find_roles(sk)
    except RigError:
        return None
    return roles, find_axes(roles, None, check_upright=False)


def _same_bones(sk: Skeleton, ck_sk: Skeleton, degrees: float) -> bool:
    a, b = sk.offsets, ck_sk.offsets
    na, nb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    both = (na > 1e-9) & (nb > 1e-9)
    if np.any((na > 1e-9) != (nb > 1e-9)):
        return False
    cos = np.sum(a[both] * b[both], axis=1) / (na[both] * nb[both])
    return bool(np.all(cos >= np.cos(np.radians(degrees))))


def choose_reference(motion: Motion, roles: Roles, name: str, check_upright: bool
                     ) -> tuple[np.ndarray, np.ndarray, Axes, str]:
    """The pose the file's bone frames are read in: its rest pose if it stands, else its first
    frame (Bandai-Namco's rest pose has every bone along one axis). Returns that pose's world
    rotations ``(J, 4)`` and positions ``(J, 3)``, its axes, and which pose it is."""
    try:
        g, p = reference_pose(motion, None)
        return g, p, find_axes(roles, p, name, check_upright), "rest pose"
    except RigError:
        if motion.n_frames == 0:
            raise
        g, p = reference_pose(motion, 0)
        try:
            return g, p, find_axes(roles, p, name, check_upright), "first frame"
        except RigError:
            find_axes(roles, None, name, check_upright)  # the rest pose's error is the clearer one
            raise


def skeleton_key(sk: Skeleton) -> tuple[tuple[str, ...], bytes, bytes]:
    """A hashable key of what roles and axes depend on: names, hierarchy and rest offsets."""
    return sk.names, np.asarray(sk.parents, np.int64).tobytes(), np.asarray(sk.offsets, np.float64).tobytes()


def _from_key(names: tuple[str, ...], parents: bytes, offsets: bytes) -> Skeleton:
    """The skeleton of a ``skeleton_key`` (no channels: roles and axes do not read them)."""
    return Skeleton(names, np.frombuffer(parents, dtype=np.int64).copy(),
                    np.frombuffer(offsets, dtype=np.float64).reshape(-1, 3).copy(), tuple(() for _ in names))


@functools.lru_cache(maxsize=8)
def _checkpoint_side(names: tuple[str, ...], parents: bytes, offsets: bytes) -> tuple[Roles, Axes, dict]:
    """Roles, axes and rest bone frames of a checkpoint's skeleton (computed once per skeleton)."""
    sk = _from_key(names, parents, offsets)
    roles = find_roles(sk, None, "the checkpoint's skeleton")
    axes = find_axes(roles, None, "the checkpoint's skeleton")
    return roles, axes, bone_frames(roles, rest_positions(sk), axes.left, axes.forward)


def fit_rig(motion: Motion, ck_skeleton: Skeleton, fill: np.ndarray, joint_map: dict[str, str] | None = None,
            name: str = "file") -> Rig:
    """The mapping of ``motion``'s skeleton onto ``ck_skeleton``; ``fill (Jc, 4)`` the local
    rotations of checkpoint joints the file lacks (its training mean). ``RigError`` when the
    file's roles cannot be found; a joint map skips the check that the body stands."""
    roles = find_roles(motion.skeleton, joint_map, name)
    ck_roles, ck_axes, frames_c = _checkpoint_side(*skeleton_key(ck_skeleton))
    g, p, axes, ref = choose_reference(motion, roles, name, check_upright=not joint_map)
    phi_f = bone_frames(roles, p, axes.body_left, axes.body_forward)
    frames_f = {j: rot.multiply(rot.conjugate(g[j]), q) for j, q in phi_f.items()}
    up, left = world_axes(motion, roles, axes)
    u = rot.from_matrix(ck_axes.frame() @ np.stack([left, up, np.cross(left, up)], axis=1).T)
    fill = rot.normalize(np.asarray(fill, dtype=float))
    rig = Rig(roles, ck_roles, axes, ck_axes, u, ck_axes.leg / axes.leg, frames_f, dict(frames_c), fill, ref, up,
              ck_skeleton)
    align_hinges(rig, motion)
    untwist_forearms(rig, motion)
    return rig


TWIST_SLACK = np.radians(10.0)  # a forearm twisting this far from the training data's is given its twist


def twist_about(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The twist ``(..., 4)`` of rotations ``q (..., 4)`` about ``axis (3,)`` (swing-twist), w >= 0."""
    t = np.concatenate([q[..., :1], (q[..., 1:] @ axis)[..., None] * axis], axis=-1)
    t = rot.normalize(t)
    return t * np.where(t[..., :1] < 0, -1.0, 1.0)


def untwist_forearms(rig: Rig, motion: Motion) -> None:
    """Forearms whose twist about their own bone (the palm turning) leaves the training data's by
    more than ``TWIST_SLACK`` are given the training mean's twist for the model; the file keeps its
    own (``back`` applies world changes), so the elbow is styled instead of held. The training data's
    forearms hardly twist; another rig's rest pose may turn the palm another way (Bandai-Namco)."""
    step = max(1, motion.n_frames // 256)
    on_ck = rig.onto(motion.copy(rotations=motion.rotations[::step], translations=motion.translations[::step]))
    out = []
    for side in ("left", "right"):
        j = rig.ck_roles.joints[f"{side}_forearm"]
        axis = rig._twist_axis(j)
        d = rot.multiply(twist_about(on_ck.rotations[:, j], axis), rot.conjugate(twist_about(rig.fill[j], axis)))
        if np.any(2.0 * np.arccos(np.clip(np.abs(d[:, 0]), 0.0, 1.0)) > TWIST_SLACK):
            out.append(j)
    rig.untwist = tuple(out)


HINGE_SLACK = np.radians(20.0)  # elbows and knees whose hinge is this close to the training data's are left
MIN_BEND = np.radians(30.0)  # a limb that bends less than this does not tell its hinge well enough


def align_hinges(rig: Rig, motion: Motion) -> None:
    """Turn each arm's upper arm and forearm about the arm's rest axis so that the elbow's hinge, as
    the clip bends it, lies where the training data's does.

    A rest pose says where a bone points but not how it is turned about itself: a CMU conversion's
    arms, read with the same convention as the training skeleton's, bend their elbows about an axis
    30 degrees away, which the network has never seen (measured: 33 sd). Bone directions do not
    change (the turn is about the bone), only which way the joint's rotation reads as a hinge."""
    from ..footlock import knee_hinge

    step = max(1, motion.n_frames // 256)
    on_ck = rig.onto(motion.copy(rotations=motion.rotations[::step], translations=motion.translations[::step]))
    sk = rig.ck_skeleton
    for side in ("left", "right"):
        for upper, lower in (("upper_arm", "forearm"),):  # knees: measured within 9 degrees on every wild file
            u, low = rig.ck_roles.joints[f"{side}_{upper}"], rig.ck_roles.joints[f"{side}_{lower}"]
            b = sk.offsets[low] / np.linalg.norm(sk.offsets[low])  # the limb's rest axis
            h, h0 = knee_hinge(on_ck.rotations[:, low], MIN_BEND), knee_hinge(rig.fill[low][None], 1e-3)
            if h is None or h0 is None:
                continue
            h, h0 = h - (h @ b) * b, h0 - (h0 @ b) * b
            angle = float(np.arctan2(np.cross(h0, h) @ b, h0 @ h))
            if abs(angle) > HINGE_SLACK:
                turn = rot.conjugate(rot.from_axis_angle(b, angle))
                for j in (u, low):
                    rig.frames_c[j] = rot.multiply(turn, rig.frames_c[j])

