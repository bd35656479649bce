"""Fitting a ``Rig``: which pose a file's bone frames are read in, the file's and the checkpoint's
sides of the fit (cached per skeleton), and whether a file is on the checkpoint's own skeleton."""
from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from .. import planar as pq
from .. import rotations as rot
from ..motion import Motion, Skeleton, forward_kinematics
from .confirm import confirm_roles
from .axes import Axes, axes_step, bone_height, find_axes, leg_joints, legs_step, rest_positions, world_axes
from .frames import bone_frames, limb_order, reference_pose
from .mapping import Rig, _rest_turns
from .motion_frames import BODY, HINGE, PerFrame, clip_frames, per_frame_clip
from .roles import CHAINS, SIDES, RigError, Roles, find_roles
from .twist import align_hinges, untwist_forearms
from .world import _ancestry, _world_positions, world_by_joint

_IDENT = np.array([1.0, 0.0, 0.0, 0.0])
_TORSO = ("hips", "spine", "neck", "head")  # the chains whose motion reading needs the shoulders' line
_ENDS = ("head",) + tuple(f"{s}_{r}" for s in SIDES for r in ("hand", "toe"))  # the limbs' own ends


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
    frame that stands (Bandai-Namco's rest pose has every bone along one axis; a take, or a styled
    output, may start mid-stride with a leg swung far back). Returns that pose's world rotations
    ``(J, 4)`` and positions ``(J, 3)``, its axes, and which pose it is."""
    try:
        g, p = reference_pose(motion, None)
        return g, p, find_axes(roles, p, name, check_upright), "rest pose"
    except RigError:
        if motion.n_frames == 0:
            raise
        k = _first_standing_frame(motion, roles, name, check_upright)
        if k is None:
            find_axes(roles, None, name, check_upright)  # the rest pose's error is the clearer one
            raise
        g, p = reference_pose(motion, k)
        return g, p, find_axes(roles, p, name, check_upright), "first frame" if k == 0 else f"frame {k}"


SCAN_FRAMES = 512  # frames tried, evenly spread, for one that stands


def _first_standing_frame(motion: Motion, roles: Roles, name: str, check_upright: bool) -> int | None:
    """The first frame (of ``SCAN_FRAMES`` spread over the clip, frame 0 first) in which the body
    stands as ``find_axes`` asks, or None."""
    j = roles.joints
    joints = sorted({j["hips"], roles.top()} | {j[f"{s}_{r}"] for s in SIDES for r in ("upper_leg", "foot")})
    step = max(1, motion.n_frames // SCAN_FRAMES)
    frames = np.arange(0, motion.n_frames, step)
    p = forward_kinematics(motion.copy(rotations=motion.rotations[frames], translations=motion.translations[frames]),
                           joints)[1]
    for i, k in enumerate(frames):
        try:
            find_axes(roles, p[i], name, check_upright)
            return int(k)
        except RigError:
            continue
    return None


def skeleton_key(sk: Skeleton) -> tuple[tuple[str, ...], bytes, bytes]:
    """A hashable key of what roles and axes depend on: names, hierarchy and rest offsets."""
    return sk.names, np.asarray(sk.parents, np.int64).tobytes(), np.asarray(sk.offsets, np.float64).tobytes()


@functools.lru_cache(maxsize=64)
def _rest_positions(names: tuple[str, ...], parents: bytes, offsets: bytes) -> np.ndarray:
    """``rest_positions`` of a skeleton by its ``skeleton_key``, once per skeleton (read-only)."""
    p = rest_positions(_from_key(names, parents, offsets))
    p.flags.writeable = False
    return p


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


def _file_frames(motion: Motion, roles: Roles, name: str, check_upright: bool
                 ) -> tuple[Roles, Axes, dict[int, np.ndarray], str, np.ndarray]:
    """The file's side of the fit that its skeleton and reference pose fix: roles, axes, per chain
    joint its bone frame in joint coordinates, which pose (``choose_reference``) and that pose's
    world rotations ``(J, 4)``."""
    g, p, axes, ref = choose_reference(motion, roles, name, check_upright)
    phi_f = bone_frames(roles, p, axes.body_left, axes.body_forward)
    joints = list(phi_f)  # one product for all (the same bits as one per joint)
    q = rot.multiply(rot.conjugate(g[joints]), np.stack([phi_f[j] for j in joints]))
    return roles, axes, dict(zip(joints, q)), ref, g


@functools.lru_cache(maxsize=64)
def _standing_rest(names: tuple[str, ...], parents: bytes, offsets: bytes
                   ) -> tuple[Roles, Axes, dict[int, np.ndarray]] | None:
    """``_file_frames`` of a skeleton (no joint map) whose rest pose stands, which depends on the
    skeleton alone: computed once per skeleton, as a folder of one rig's takes asks again and
    again (the roles' skeleton is the key's, with no channels: the fit puts the file's own in).
    None when its roles cannot be found or its rest pose does not stand: the fit then reads the
    file as it is, to name it in its error or to read the first frame."""
    sk = _from_key(names, parents, offsets)
    try:
        empty = Motion(sk, np.zeros((0, sk.n_joints, 4)), np.zeros((0, sk.n_joints, 3)), 1.0)
        roles, axes, frames_f, ref, _ = _file_frames(empty, find_roles(sk), "file", True)
    except RigError:
        return None
    for q in frames_f.values():
        q.flags.writeable = False  # shared by every rig of this skeleton
    return (roles, axes, frames_f) if ref == "rest pose" else None


@functools.lru_cache(maxsize=64)
def _axes_turn(ck_frame: bytes, left: bytes, up: bytes) -> np.ndarray:
    """``u (4,)``, turning the file's axes (world ``left`` and ``up``, ``(3,)`` as bytes) into the
    checkpoint's (its axes' ``frame()``, ``(3, 3)``): snapped axes, so a few turns serve every
    file (read-only)."""
    left, up = np.frombuffer(left), np.frombuffer(up)
    u = rot.from_matrix(np.frombuffer(ck_frame).reshape(3, 3) @ np.stack([left, up, np.cross(left, up)], axis=1).T)
    u.flags.writeable = False
    return u


def fit_rig(motion: Motion, ck_skeleton: Skeleton, fill: np.ndarray, joint_map: dict[str, str] | None = None,
            name: str = "file", ck_frames: dict[int, np.ndarray] | None = None) -> Rig:
    """The mapping of ``motion``'s skeleton onto ``ck_skeleton``; ``fill (Jc, 4)`` the local
    rotations of checkpoint joints the file lacks (its training mean). ``RigError`` when the
    file's roles cannot be found; a joint map skips the check that the body stands.

    ``ck_frames``: the checkpoint's motion frames (``motion_frames``; checkpoint joint -> ``(2, 4)``,
    its hinge and body readings), when it has them: then every chain both skeletons hold is read by
    the file's own motion frames (joint positions only), not by its rest pose; a ``PerFrame`` one's
    on every frame (``Rig.per_frame``: the joints so read, with the clip's constant frame of each,
    which ``Rig.reads`` divides out again), and the forearms are not given the training twist: the
    reading takes their twist from the elbow, as on the training clips."""
    ck_roles, ck_axes, frames_c = _checkpoint_side(*skeleton_key(ck_skeleton))
    standing = None if joint_map else _standing_rest(*skeleton_key(motion.skeleton))
    if standing is not None:
        roles, axes, frames_f = standing
        roles, frames_f, ref, g_ref = replace(roles, skeleton=motion.skeleton), dict(frames_f), "rest pose", None
    else:
        roles = find_roles(motion.skeleton, joint_map, name)
        roles, axes, frames_f, ref, g_ref = _file_frames(motion, roles, name, check_upright=not joint_map)
    overruled = {}
    if motion.n_frames:  # the motion's geometry confirms the roles the names gave
        confirmed, overruled = confirm_roles(motion, roles, joint_map, name)
        if overruled:
            roles, axes, frames_f, ref, g_ref = _file_frames(motion, confirmed, name, check_upright=not joint_map)
    # the frames ``world_axes`` reads tell how the elbows bend and twist too; the legs' forward
    # kinematics is kept for ``onto`` (``_file_world``), which reads the hips and upper legs
    frames = slice(None, None, axes_step(motion.n_frames))
    q = motion.rotations[frames]
    chain = _ancestry(motion.skeleton.parents, leg_joints(roles))
    world = world_by_joint(q, motion.skeleton.parents, chain)
    k = legs_step(len(q))
    legs = _world_positions(world[..., ::k], motion.translations[frames][::k], motion.skeleton.parents,
                            leg_joints(roles))
    up, left = world_axes(motion, roles, axes, legs)
    u = _axes_turn(ck_axes.frame().tobytes(), np.asarray(left, float).tobytes(), np.asarray(up, float).tobytes())
    fill = rot.normalize(np.asarray(fill, dtype=float))
    frames_c = dict(frames_c)
    per_frame, whole = None, None
    if ck_frames is not None and motion.n_frames:  # and the body's size from its bones, not its rest pose
        ref, read, whole = _read_by_motion(motion, roles, ck_roles, ck_frames, frames_f, frames_c)
        axes = replace(axes, height=bone_height(roles, axes.leg))
        if isinstance(ck_frames, PerFrame):  # the ends keep their own turn, read by the clip's frame
            ends = {j for chain in _ENDS for j in roles.chains[chain]}
            per_frame = {j: frames_f[j] for j in read if j not in ends and j in whole[2].own}
    _end_frames(roles, ck_roles, g_ref, frames_f, frames_c, keep=per_frame or {})
    rig = Rig(roles, ck_roles, axes, ck_axes, u, ck_axes.leg / axes.leg, frames_f, frames_c, fill, ref, up,
              ck_skeleton, overruled=overruled, per_frame=per_frame, _pose=(q.copy(), world, chain),
              _whole=None if whole is None else (motion,) + whole)
    if per_frame is not None:  # the forearm's twist is read from its elbow, as on the training clips
        _unread_by_the_training_mean(rig, motion, ck_frames)
        return rig
    if not all(f"{s}_{r}" in ck_roles.joints for s in SIDES for r in ("upper_arm", "forearm", "hand")):
        return rig  # a checkpoint trained on a skeleton without arms or hands: no elbow to read
    local = forearm_locals(rig, q)
    if ck_frames is None and align_hinges(rig, local):  # the arms' checkpoint frames turned: read anew
        local = forearm_locals(rig, q)
    untwist_forearms(rig, local)
    return rig


def _unread_by_the_training_mean(rig: Rig, motion: Motion, ck_frames: PerFrame) -> None:
    """With a ``PerFrame`` checkpoint, the file's chain joints that no position of this file reads
    where the checkpoint's joint is read by its positions (an arm without a hand, the top of a neck
    without a head): no position shows such a joint's turn, and the rest pose's reading of it
    (``_end_frames``) is the rig's own (a natural rest pose turns it). So each is read, as the ends
    are, by its own rotation with one constant per clip: ``frames_f`` set so that the clip's mean
    of the checkpoint joint's local rotation is the training mean (``fill``). That local rotation is
    ``Y(t) Ff Fc^-1`` and ``Y`` turns with the file's axes, so the reading is the same on any rig; the
    clip's own mean pose of the joint is not kept. Joints are set from the root down, each read with
    its parent's constant already set."""
    onto_from, _ = rig._sources()
    source = {}
    for c, f in sorted(onto_from.items()):
        if f is not None and f not in source:
            source[f] = c
    ends = {j for chain in _ENDS for j in rig.roles.chains[chain]}
    ck_ends = {c for chain in _ENDS for c in rig.ck_roles.chains[chain]}
    todo = [f for chain, _, _, _ in CHAINS for f in rig.roles.chains[chain]
            if f not in ends and f not in rig.per_frame and source.get(f) in ck_frames and source[f] not in ck_ends]
    if not todo or motion.n_frames == 0:
        return
    for f in sorted(todo):  # parents before children, as a BVH file lists them
        c = source[f]
        q = rig.onto(motion).rotations[:, c]
        q = np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0, -q, q)
        mean, fc = rot.normalize(q.mean(axis=0)), rig.frames_c[c]
        turn = rot.multiply(rot.multiply(rot.conjugate(fc), rot.conjugate(mean)), rot.multiply(rig.fill[c], fc))
        rig.frames_f[f] = rot.normalize(rot.multiply(rig.frames_f[f], turn))
        rig._plan = None  # ``onto``'s plan read the old frames


def _read_by_motion(motion: Motion, roles: Roles, ck_roles: Roles, ck_frames: dict[int, np.ndarray],
                    frames_f: dict[int, np.ndarray], frames_c: dict[int, np.ndarray]
                    ) -> tuple[str, list[int], tuple | None]:
    """``frames_f`` and ``frames_c`` of every chain both skeletons hold, and both sides of it have
    motion frames for, replaced in place by the motion frames: the file's from its own clip, the
    checkpoint's stored reading, the hinge reading where the clip bends that limb enough to tell
    its hinge, else the body reading on both sides. Returns how the frames were read, the file
    joints read so, and with a ``PerFrame`` checkpoint the clip's whole reading
    (``motion_frames.per_frame_clip``), which ``Rig.reads`` then need not compute again. A file
    without both arms keeps the rest pose's reading of its torso: the motion reads the torso's left
    by the shoulders' line, which the file has not. With a ``PerFrame`` checkpoint the clip's frames
    are of the per-frame reading (one reading)."""
    if isinstance(ck_frames, PerFrame):
        mine, told, whole = per_frame_clip(motion, roles)
    else:
        (mine, told), whole = clip_frames(motion, roles), None
    armless = not all(f"{s}_upper_arm" in roles.joints for s in SIDES)
    read = []
    for chain, _, _, _ in CHAINS:
        f_joints, c_joints = roles.chains[chain], ck_roles.chains[chain]
        if not f_joints or not c_joints or not all(j in mine for j in f_joints) \
                or not all(c in ck_frames for c in c_joints) \
                or (armless and chain in _TORSO and not isinstance(ck_frames, PerFrame)):
            continue
        k = HINGE if told[f_joints[0]] else BODY
        frames_f.update({j: mine[j][k] for j in f_joints})
        frames_c.update({c: ck_frames[c][k] for c in c_joints})
        read += f_joints
    return "motion", read, whole



def _end_frames(roles: Roles, ck_roles: Roles, g_ref: np.ndarray | None, frames_f: dict[int, np.ndarray],
                frames_c: dict[int, np.ndarray], keep=()) -> None:
    """``frames_f`` of the file joints that end their limb where the checkpoint's joint of that
    role goes on (a foot with no toe, a forearm with no hand, a chest with nothing above it),
    replaced in place. No bone of its own tells such a joint's frame (``bone_frames`` and
    ``motion_frames`` give it the frame of the bone before it), so it is given the one that sits
    to the joint before it as the checkpoint's does at rest, in the file's reference pose (world
    rotations ``g_ref (J, 4)``, None for the rest pose): a foot as flat, a forearm as straight, as
    the rest poses hold them. A foot read as its shin would point the checkpoint's down the shin.
    No position tells such a joint's turn, so this reading depends on the file's rest pose, even
    with motion frames. Joints in ``keep`` (read on every frame, ``motion_frames._virtual_toe``) are
    left as they are."""
    sk_f, sk_c = roles.skeleton, ck_roles.skeleton
    after_f, after_c = limb_order(roles), limb_order(ck_roles)
    rest_f = None
    for chain, _, _, _ in CHAINS:
        f_joints, c_joints = roles.chains[chain], ck_roles.chains[chain]
        if chain in _ENDS or not f_joints or not c_joints:
            continue
        j, c = f_joints[-1], c_joints[-1]
        if j in keep:
            continue
        p, cp = int(sk_f.parents[j]), int(sk_c.parents[c])
        if not after_c[c] or p not in frames_f or cp not in frames_c:
            continue
        if after_f[j]:  # a joint after it along its limb, unless all at its place (as ``bone_frames`` reads it)
            rest_f = _rest_positions(*skeleton_key(sk_f)) if rest_f is None else rest_f
            tiny = 1e-6 * (float(np.ptp(rest_f, axis=0).max()) or 1.0)
            if any(np.linalg.norm(rest_f[k] - rest_f[j]) > tiny for k in after_f[j]):
                continue
        to_parent = _IDENT if g_ref is None else rot.multiply(rot.conjugate(g_ref[j]), g_ref[p])
        rel = rot.multiply(rot.conjugate(frames_c[cp]), frames_c[c])
        frames_f[j] = rot.normalize(rot.multiply(rot.multiply(to_parent, frames_f[p]), rel))


def forearm_locals(rig: Rig, rotations: np.ndarray) -> np.ndarray:
    """``(2, T, 4)``: the left and right checkpoint forearms' local rotations as ``onto`` gives them
    (before ``untwist``), from the file's local ``rotations (T, J, 4)``: where the forearm and its
    upper arm each take one file joint, the forearm's and its parent's, the constants' product
    with the file forearm's local rotation (``Rig._onto_plan``); else the upper arm's target
    inverted times the forearm's (``Rig.posed`` of the arms alone), normalised as ``_locals`` does.
    The fit reads only these, so it maps the arms alone, not the whole body (twice). A forearm's
    parent is its upper arm chain's last joint: chains are unbroken paths. An arm the file lacks
    (its upper arm or forearm) reads as the training mean (``fill``), which ``align_hinges`` and
    ``untwist_forearms`` leave as it is. Read afresh after ``align_hinges`` turns the arms' ``frames_c``."""
    fore = [rig.ck_roles.joints[f"{side}_forearm"] for side in SIDES]
    ups = [int(rig.ck_skeleton.parents[c]) for c in fore]
    plan_c, plan_f, plan_turns, _, _ = rig._onto_plan()
    at = {int(c): i for i, c in enumerate(plan_c)}
    direct = [k for k, c in enumerate(fore) if c in at]
    out = [None, None]
    for k, side in enumerate(SIDES):
        if not (rig.roles.chains[f"{side}_upper_arm"] and rig.roles.chains[f"{side}_forearm"]):
            out[k] = np.tile(rig.fill[fore[k]], (len(rotations), 1))
    if direct:
        rows = [at[fore[k]] for k in direct]
        local = plan_turns[rows] @ rotations[:, plan_f[rows]].transpose(1, 2, 0)  # (n, 4, T)
        for i, k in enumerate(direct):
            out[k] = pq.interleaved(pq.normalize(local[i]))
    for k in set(range(len(SIDES))) - set(direct):
        if out[k] is not None:
            continue
        c, p = fore[k], ups[k]
        cols, posed = rig.posed(rotations, (f"{SIDES[k]}_upper_arm", f"{SIDES[k]}_forearm"))
        at = {int(j): i for i, j in enumerate(cols)}
        t = pq.transform(_rest_turns(rig.frames_c, [p, c]), pq.pick(posed, [at[p], at[c]]))
        out[k] = pq.interleaved(pq.normalize(pq.multiply(pq.conjugate(t[:, 0]), t[:, 1])))
    return np.stack(out)
