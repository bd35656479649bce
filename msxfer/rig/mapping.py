"""A ``Rig``: how one file's skeleton maps onto a checkpoint's, and the mapping onto it and back.

Onto: every checkpoint joint with a role takes the world orientation of the file's joint of that
role (``bone_frames`` matched, so rest poses, joint axes, up axes and units may differ; twist is
kept since whole orientations are matched); a chain of another length (three spine joints for two)
is interpolated along its length; joints the file lacks take the checkpoint's training mean local
rotation (and the model then reads the fingers among them as the body predicts them, ``rig.fill``).
The trajectory is scaled by the ratio of leg lengths.

Back: the model's change of each joint's world orientation, ``D = G_out G_in^-1``, is applied to the
file joint of that role (an extra spine joint takes its share of the chain's change); every other
joint keeps its local rotation. Translations (root path, bone lengths) are never touched, so
``back(c, m, m)`` is ``c`` and strength 0 is the identity.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import planar as pq
from .. import rotations as rot
from ..motion import Motion, Skeleton, chain_kinematics, forward_kinematics
from .axes import Axes
from .chains import _along, _base, _chain_sources, chain_arcs, chain_picks
from .roles import CHAINS, SIDES, Roles
from .twist import twist_about
from .world import _ancestry, _below, _locals, _positions, _read_only, world_by_joint

_IDENT = np.array([1.0, 0.0, 0.0, 0.0])
SPAN = 1024  # frames mapped at a time, so that a span's arrays stay in the cache (all per frame: the same bits)
# frames up to which ``onto`` keeps what ``back`` reads of the same clip again (the file's world rotations, the
# per-frame reading); a longer take has them computed again, so that they do not stay in memory while it is styled
KEEP = 4096
_PLANS: dict = {}  # ``Rig._onto_plan`` per pair of skeletons, untwist and rest frames


def _with(motion: Motion, rotations: np.ndarray) -> Motion:
    """``motion`` with other local rotations, sharing its translations (which the mapping never
    changes): a 10-minute take's are not copied for each step."""
    return replace(motion, rotations=rotations)


def _spans(t: int) -> list[slice]:
    """``SPAN``-frame slices covering ``t`` frames (one, empty, for none)."""
    return [slice(a, min(t, a + SPAN)) for a in range(0, t, SPAN)] or [slice(0, 0)]


@dataclass
class Rig:
    """How one file skeleton maps onto a checkpoint's. ``u (4,)`` turns file axes into the
    checkpoint's; ``scale`` file units -> checkpoint units; ``frames_f``/``frames_c``: per chain
    joint its bone frame in joint coordinates (file) and world rest coordinates (checkpoint);
    ``fill (Jc, 4)``: local rotations for checkpoint joints the file lacks. ``_pose``: the last
    clip's rotations, world rotations and which joints those hold (``_file_world``), which the fit,
    ``onto`` and ``back`` all read."""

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
    overruled: dict = field(default_factory=dict)  # role -> (joint its name gave, joint the geometry gives)
    # file joint -> its constant ``Ff`` (``frames_f``), for the joints read by motion frames on every
    # frame (``reads``); None: the file's own rotations are read
    per_frame: dict[int, np.ndarray] | None = None
    _pose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)
    _paired: tuple[tuple[int, ...], dict[int, int]] | None = field(default=None, repr=False, compare=False)
    _plan: tuple | None = field(default=None, repr=False, compare=False)
    _from: tuple[dict, dict] | None = field(default=None, repr=False, compare=False)
    _key: tuple | None = field(default=None, repr=False, compare=False)
    _pick: dict | None = field(default=None, repr=False, compare=False)
    _reading: tuple | None = field(default=None, repr=False, compare=False)  # (motion, reads(motion), its world), until ``back``
    _whole: tuple | None = field(default=None, repr=False, compare=False)  # (motion, world, frames, shape) the fit read

    @property
    def skeleton(self) -> Skeleton:
        return self.roles.skeleton

    @property
    def world_axes(self) -> Axes:
        """``axes`` with ``up`` the file's world up (``up``), as its motion stands: a rest pose may
        stand along another axis than the takes do (a Y-up rest under a Z-up world)."""
        return replace(self.axes, up=np.asarray(self.up, dtype=float))

    def reads(self, motion: Motion) -> Motion:
        """``motion`` as the model reads it: itself, or with ``per_frame`` each of those joints given
        the world rotation ``Phi(t) Ff^-1``, ``Phi(t)`` its motion frame on each frame from joint
        positions alone (``motion_frames.world_frames``), so that ``onto`` gives the checkpoint
        joint ``u Phi(t) Fc^-1`` whatever the file's joint axes, rest pose and twist; the other
        joints keep their local rotations. Translations are kept. A clip the fit read whole reuses
        that reading; a longer one is read ``SPAN`` frames at a time, with the clip's ``_Shape``."""
        if self.per_frame is None:
            return motion
        from .motion_frames import clip_shape, world_frames

        if self._reading is not None and self._reading[0] is motion:  # ``onto`` read it, and ``back`` asks again
            return self._reading[1]
        world, phi, shape = None, None, None
        if self._whole is not None and self._whole[0] is motion:  # the fit read this clip
            _, world, phi, shape = self._whole
            self._whole = None
        joints = sorted(self.per_frame)
        constants = rot.conjugate(np.stack([self.per_frame[j] for j in joints])) if joints else None
        if phi is None:  # read a block of frames at a time: what each frame reads is its own
            shape = clip_shape(motion, self.roles) if shape is None else shape
            rotations = np.empty_like(motion.rotations)
            for span in _spans(motion.n_frames):
                part = motion.copy(rotations=motion.rotations[span], translations=motion.translations[span])
                w, pos = forward_kinematics(part)
                rotations[span] = self._read_frames(part, w, world_frames(pos, self.roles, w, shape), joints, constants)
            read = _with(motion, rotations)
        else:
            read = _with(motion, self._read_frames(motion, world, phi, joints, constants))
        self._reading = (motion, read, world) if motion.n_frames <= KEEP else None
        return read

    def _read_frames(self, motion: Motion, world: np.ndarray, phi: dict, joints: list[int], constants) -> np.ndarray:
        """``reads``'s local rotations of ``motion`` from its world rotations and per-frame reading."""
        new = world.copy()
        if joints:
            frames = rot.from_matrix(np.stack([phi[j] for j in joints], axis=1))  # (T, n, 4), one conversion
            new[:, joints] = rot.multiply(frames, constants)
        return _rotations_of(self.skeleton, new, joints, motion.rotations)

    def onto(self, motion: Motion) -> Motion:
        """``motion`` (on the file's skeleton) on the checkpoint's skeleton, ``SPAN`` frames at a time.
        With ``per_frame``, of ``reads(motion)``.

        A joint whose target and its parent's come from a file joint and that joint's parent alone
        (``_onto_plan``) has the local rotation of the file joint between the constants of both:
        ``Fc_p Ff_p^-1 q Ff Fc^-1``, one matrix product, the same to rounding as from the world
        rotations (``_targets``, then ``_locals``), which the other joints take."""
        motion = self.reads(motion)
        hips = self.roles.joints["hips"]
        ck_sk = self.ck_skeleton
        direct, files, turns, chains, write = self._onto_plan()
        world = self._file_world(motion.rotations, keep=motion.n_frames <= KEEP, joints=self._read(self._pairs(chains)))
        rotations = np.empty((motion.n_frames, ck_sk.n_joints, 4))
        roles = np.zeros(ck_sk.n_joints, dtype=bool)  # the joints both skeletons have (the others filled)
        roles[np.concatenate([direct, write])] = True
        for span in _spans(motion.n_frames):
            cols, target = self._targets(world[..., span], chains)
            self._untwist(cols, target)
            _locals(ck_sk, cols, target, self.fill, rotations[span], write, roles)
            if len(direct):
                local = np.matmul(turns, np.take(motion.rotations[span], files, axis=1).transpose(1, 2, 0))
                rotations[span, direct] = pq.normalize(local.transpose(1, 0, 2)).transpose(2, 1, 0)
        trans = np.tile(ck_sk.offsets, (motion.n_frames, 1, 1))
        # the file's origin is its floor, as the training data's is
        u = np.broadcast_to(self.u, (motion.n_frames, 4))
        trans[:, 0] = self.scale * rot.rotate(u, _positions(motion, hips))
        return Motion(ck_sk, rotations, trans, motion.frame_time)

    def _onto_plan(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...], np.ndarray]:
        """How ``onto`` maps: the checkpoint joints ``direct (n,)`` whose local rotation is that of one
        file joint ``files (n,)`` between constants (``turns (n, 4, 4)``): they and their parents
        each take the world rotation of one file joint (``_along`` slerps none), the file joint's
        parent's for the parent, and neither is given the training twist; then the chains whose
        world rotations the others need (theirs and their parents') and those others ``write``.
        Computed once per ``untwist`` and rest frames (``align_hinges`` turns ``frames_c`` and lets it
        go), and shared by the rigs with the same (``_PLANS``)."""
        if self._plan is not None and self._plan[0] == self.untwist:
            return self._plan[1]
        self._sources()
        key = (self._key, self.untwist) + tuple(b"".join(frames[j].tobytes() for j in sorted(frames))
                                                for frames in (self.frames_c, self.frames_f))
        plan = _PLANS.get(key)
        if plan is None:  # one rig's takes share it (unless a clip's elbows turned its frames_c)
            plan = self._make_plan()
            if len(_PLANS) >= 256:
                _PLANS.clear()
            _PLANS[key] = plan
        self._plan = (self.untwist, plan)
        return plan

    def _make_plan(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...], np.ndarray]:
        """``_onto_plan`` computed (read-only arrays: shared by the rigs of one pair of skeletons)."""
        onto_from, _ = self._sources()
        sk_c, sk_f = self.ck_skeleton, self.skeleton
        direct, files = [], []
        for c, f in sorted(onto_from.items()):
            p = int(sk_c.parents[c])
            fp = onto_from.get(p)
            if f is None or fp is None or c in self.untwist or p in self.untwist or int(sk_f.parents[f]) != fp:
                continue
            direct.append(c), files.append(f)
        turns = _local_turns(self, direct, files)
        write = sorted(set(onto_from) - set(direct))
        need = set(write)
        for c in write:  # and the joint each hangs from: past the joints the file lacks (filled), the first it has
            p = int(sk_c.parents[c])
            while p >= 0 and p not in onto_from:
                p = int(sk_c.parents[p])
            need.add(p)
        chains = tuple(chain for chain, _ in self._pairs() if need & set(self.ck_roles.chains[chain]))
        plan = (np.array(direct, dtype=np.int64), np.array(files, dtype=np.int64), turns, chains,
                np.array(write, dtype=np.int64))
        for a in (plan[0], plan[1], plan[2], plan[4]):
            a.flags.writeable = False
        return plan

    def _targets(self, world: np.ndarray, chains: tuple[str, ...] | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The checkpoint joints ``cols (n,)`` that have a role and the world rotations
        ``(4, n, T)`` (planar, ``msxfer.planar``) ``onto`` gives them before ``untwist``, from
        the file's world rotations ``world`` (``_file_world``, or some frames of it); of ``chains``
        only when given."""
        cols, posed = self._posed(world, chains)
        return cols, pq.transform(_rest_turns(self.frames_c, cols), posed)

    def _untwist(self, cols: np.ndarray, target: np.ndarray) -> None:
        """``target`` (``_targets``) with the ``untwist`` joints given the training data's twist, in place."""
        where = {int(c): k for k, c in enumerate(cols)}
        for j in self.untwist:
            parent = pq.interleaved(target[:, where[int(self.ck_skeleton.parents[j])]])
            twisted = self._with_training_twist(parent, pq.interleaved(target[:, where[j]]), j)
            target[:, where[j]] = pq.planar(twisted)

    def posed(self, rotations: np.ndarray, chains: tuple[str, ...] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """``_targets`` before the checkpoint's rest bone frames: per joint ``cols (n,)``, ``u`` times
        the file's posed bone frame, planar ``(4, n, T)``, from its local ``rotations (T, J, 4)``
        (what the fit computes once while it turns ``frames_c``)."""
        return self._posed(self._file_world(rotations), chains)

    def _posed(self, world: np.ndarray, chains: tuple[str, ...] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """``posed`` from the file's world rotations ``world (4, J, T)`` (``_file_world``).

        Every product covers all the joints at once (one call per step, not per joint: on clips of a
        few hundred frames the calls cost more than the arithmetic), on planar arrays (picking
        joints copies whole blocks, and each component is a contiguous plane); the constant turns
        on either side, ``u`` and the bone frames, are one matrix per joint (``planar.transform``)."""
        pairs = self._pairs(chains)
        joints = sorted(self.frames_f) if chains is None else sorted(self._read(pairs))
        turn = pq.left_matrices(self.u) @ pq.right_matrices(np.stack([self.frames_f[j] for j in joints]))
        bones = pq.transform(turn, pq.pick(world, joints))  # posed frames, in the checkpoint's axes
        values = {j: bones[:, k] for k, j in enumerate(joints)}
        cols, frames = [], []
        for chain, kind in pairs:
            c_joints, f_joints = self.ck_roles.chains[chain], self.roles.chains[chain]
            cols += c_joints
            frames += _along(f_joints, values, _base(self.roles, chain, values), self._picks()[chain][0])
        return np.array(cols, dtype=np.int64), np.stack(frames, axis=1)

    def _pairs(self, chains: tuple[str, ...] | None = None) -> list[tuple[str, str]]:
        """(chain, kind) of the chains (of ``chains`` when given) both skeletons have."""
        return [(chain, kind) for chain, _, kind, _ in CHAINS if (chains is None or chain in chains)
                and self.ck_roles.chains[chain] and self.roles.chains[chain]]

    def _read(self, pairs: list[tuple[str, str]]) -> set[int]:
        """The file joints whose bone frames ``_along`` reads for ``pairs`` (chain, kind): each
        chain's joints and, for a bend chain, the chain joint it hangs from."""
        out = set()
        for chain, kind in pairs:
            f_joints = self.roles.chains[chain]
            out.update(f_joints)
            base = int(self.skeleton.parents[f_joints[0]])
            if kind == "bend" and base in self.frames_f:
                out.add(base)
        return out

    def _twist_axis(self, j: int) -> np.ndarray:
        """``(3,)`` the bone axis of checkpoint joint ``j`` in its own frame (toward its child)."""
        sk = self.ck_skeleton
        child = next(c for c in range(sk.n_joints) if sk.parents[c] == j)
        return sk.offsets[child] / np.linalg.norm(sk.offsets[child])

    def _with_training_twist(self, parent: np.ndarray, target: np.ndarray, j: int) -> np.ndarray:
        """World rotation ``(T, 4)`` of checkpoint joint ``j`` (now ``target``, its parent's
        ``parent``) whose local rotation keeps its swing (where the bone points) and takes the
        training mean's twist about the bone."""
        local = rot.multiply(rot.conjugate(parent), target)
        axis = self._twist_axis(j)
        swing = rot.multiply(local, rot.conjugate(twist_about(local, axis)))
        return rot.multiply(parent, rot.multiply(swing, twist_about(self.fill[j], axis)))

    def _file_world(self, rotations: np.ndarray, keep: bool = True, joints=None) -> np.ndarray:
        """World rotations ``(4, J, T)`` (planar) of the file's chain joints and their ancestors
        (not the fingers and face; the other joints unset), or of ``joints`` and theirs only, for its
        local ``rotations (T, J, 4)``; not to be written to.

        A transfer reads them three times, all of one clip: the fit (when it reads every frame;
        ``fit_rig`` leaves its own here), ``onto`` and ``back``. So the last ones are kept
        (``keep``) with a copy of the rotations they are of, and given again only for rotations
        equal to those: a clip changed in between is computed afresh."""
        need = _ancestry(self.skeleton.parents, self.frames_f if joints is None else joints)
        kept = self._pose
        if kept is not None and kept[0].shape == rotations.shape and np.array_equal(kept[0], rotations):
            if np.any(need & ~kept[2]):  # the joints not yet computed, into the kept array
                world_by_joint(rotations, self.skeleton.parents, need, world=kept[1], known=kept[2])
                self._pose = kept = (kept[0], kept[1], need | kept[2])
            return _read_only(kept[1])
        if not need.any():  # nothing to compute (``back`` of a clip whose chain joints are all paired)
            return np.empty((4, self.skeleton.n_joints, len(rotations)))
        world = world_by_joint(rotations, self.skeleton.parents, need)
        if keep:
            self._pose = (rotations.copy(), world, need)
        return _read_only(world)

    def _sources(self) -> tuple[dict[int, int | None], dict[int, int | None]]:
        """Per checkpoint chain joint the one file joint ``onto`` reads for it, and per file chain
        joint the one checkpoint joint ``back`` reads for it; None where ``_along`` slerps two.
        They depend on the two skeletons' chains alone: computed once per pair (``_chain_sources``)."""
        if self._from is None:
            chains = lambda roles: tuple((c, roles.chains[c]) for c, *_ in CHAINS)  # noqa: E731
            picks = tuple((c, onto, back) for c, (onto, back) in self._picks().items())
            self._key = (chains(self.ck_roles), chains(self.roles), picks)
            self._from = _chain_sources(*self._key)
        return self._from

    def back_reads(self) -> dict[int, int | None]:
        """Per file chain joint the one checkpoint joint whose change ``back`` gives it, None where it
        reads the joint below the chain."""
        return dict(self._sources()[1])

    def _picks(self) -> dict[str, tuple[tuple[int, ...], tuple[int, ...]]]:
        """Per chain both skeletons hold, which file joint each checkpoint joint reads (``onto``)
        and which checkpoint joint each file joint reads (``back``): ``chains.chain_picks`` by where
        the joints sit along the chain."""
        if self._pick is None:
            out = {}
            for chain, kind in self._pairs():
                c, f = self.ck_roles.chains[chain], self.roles.chains[chain]
                ac, af = chain_arcs(self.ck_skeleton.offsets, c), chain_arcs(self.skeleton.offsets, f)
                out[chain] = (chain_picks(af, ac, kind), chain_picks(ac, af, kind))
            self._pick = out
        return self._pick

    def back(self, content: Motion, ck_in: Motion, ck_out: Motion) -> Motion:
        """``content`` with the change from ``ck_in`` (``onto(content)``) to ``ck_out`` (both on the
        checkpoint's skeleton, frame by frame) applied to its own joints. With ``per_frame``, the
        change is that given to ``reads(content)`` (``_back``), as a world change per chain joint
        applied to the file's own world rotation: the file keeps its own axes and twist. The result
        has arrays of its own."""
        out = self._back(content, ck_in, ck_out) if self.per_frame is None else self._back_read(content, ck_in, ck_out)
        return replace(out, translations=content.translations.copy())

    def _back_read(self, content: Motion, ck_in: Motion, ck_out: Motion) -> Motion:
        """``back`` with ``per_frame``."""
        read = self.reads(content)
        known = self._reading if self._reading is not None and self._reading[0] is content else None
        self._reading = None  # ``back`` is its last reader
        out = self._back(read, ck_in, ck_out)
        chain_f = sorted({f for chain, _ in self._pairs() for f in self.roles.chains[chain]})
        rotations = out.rotations  # written over a block at a time, once that block is read: less memory
        world = known[2] if known is not None else None
        for span in _spans(content.n_frames):  # a block of frames at a time: the same bits, less memory
            part = lambda m: m.copy(rotations=m.rotations[span], translations=m.translations[span])  # noqa: E731
            w_read, w_out = (chain_kinematics(part(m), chain_f)[0] for m in (read, out))  # the chain joints' only
            w_file = world[span] if world is not None else forward_kinematics(part(content))[0]  # as ``reads`` had it
            new = w_file.copy()
            change = rot.multiply(w_out[:, chain_f], rot.conjugate(w_read[:, chain_f]))
            new[:, chain_f] = rot.multiply(change, w_file[:, chain_f])
            rotations[span] = _rotations_of(self.skeleton, new, chain_f, content.rotations[span])
        return self._with_heading_of(content, _with(content, rotations), in_place=True)

    def _back(self, content: Motion, ck_in: Motion, ck_out: Motion) -> Motion:
        """``back`` of the file's own rotations.

        A file joint paired one to one with a checkpoint joint (``paired``) takes that joint's world
        rotation in ``ck_out`` turned back by the constants ``onto`` turned it by: the change
        ``G_out G_in^-1`` applied to the file's own world rotation, with ``G_in`` what ``onto``
        gave (the same to rounding, without the forward kinematics of ``ck_in`` or the file). Where
        its parent is paired with the checkpoint joint's parent too (``onto``'s direct joints), that
        is its local rotation from the checkpoint joint's by the inverse of ``onto``'s matrix. The
        others (an extra spine joint, a twist joint, a forearm given the training data's twist)
        take the change itself, shared along their chain (``_file_deltas``).

        Planar throughout, ``SPAN`` frames at a time, and only the joints that are read; the file's
        world rotations (``_file_world``, as ``onto`` left them for this clip) are let go here, its
        last reader. Joints below no chain joint keep their local rotation."""
        pairs, paired = self._pairs(), self.paired()
        sk, sk_f = self.ck_skeleton, self.skeleton
        direct, files, turns, _, _ = self._onto_plan()
        both = np.array([paired.get(f) == c and paired.get(int(sk_f.parents[f])) == int(sk.parents[c])
                         for c, f in zip(direct, files)], dtype=bool)
        direct, files, inverse = direct[both], files[both], turns[both].transpose(0, 2, 1)  # orthogonal
        chain_f = {f for chain, _ in pairs for f in self.roles.chains[chain]}
        others = sorted(chain_f - set(files.tolist()))  # the joints mapped by world rotations
        new_f = set(others) | ({int(sk_f.parents[f]) for f in others} & chain_f)  # and the parents they read
        outside = {int(sk_f.parents[f]) for f in others} - chain_f - {-1}  # a root above the hips
        moved_f = sorted(f for f in new_f if f in paired)
        rest_f = sorted(new_f - set(moved_f))
        shared = [(chain, kind) for chain, kind in pairs if set(rest_f) & set(self.roles.chains[chain])]
        read = {c for chain, _ in shared for c in self.ck_roles.chains[chain]}
        read |= {int(sk.parents[self.ck_roles.chains[chain][0]]) for chain, _ in shared} - {-1}
        need_in = _ancestry(sk.parents, read)
        need_out = need_in | _ancestry(sk.parents, [paired[f] for f in moved_f])
        world = self._file_world(content.rotations, keep=False, joints=set(rest_f) | outside)
        self._pose = None
        turns_back = self._back_turns(moved_f)
        out = content.rotations.copy()
        for span in _spans(content.n_frames):
            if len(direct):
                local = np.matmul(inverse, np.take(ck_out.rotations[span], direct, axis=1).transpose(1, 2, 0))
                out[span, files] = pq.normalize(local.transpose(1, 0, 2)).transpose(2, 1, 0)
            if not others:
                continue
            g_out = world_by_joint(ck_out.rotations[span], sk.parents, need_out)
            moved = pq.transform(turns_back, pq.pick(g_out, [paired[f] for f in moved_f]))
            new = {f: moved[:, k] for k, f in enumerate(moved_f)}
            if shared:
                g_in = world_by_joint(ck_in.rotations[span], sk.parents, need_in)
                js = np.flatnonzero(need_in)
                d = self._in_file_axes(pq.multiply(pq.pick(g_out, js), pq.conjugate(pq.pick(g_in, js))))
                d_c = {j: d[:, k] for k, j in enumerate(js.tolist())}
                rest = self._file_deltas(d_c, shared)
                moved = pq.multiply(np.stack([rest[f] for f in rest_f], axis=1), pq.pick(world[..., span], rest_f))
                new.update({f: moved[:, k] for k, f in enumerate(rest_f)})
            self._changed_locals(new, world[..., span], out[span], others)
        return self._with_heading_of(content, _with(content, out), in_place=True)

    def _with_heading_of(self, content: Motion, out: Motion, in_place: bool = False) -> Motion:
        """``out`` with its heading (``facing``: its hips read as the checkpoint reads its own) set to
        ``content``'s, exactly: the change of the hips, applied to the file's own hips, turns that
        heading by a little (1e-3 radians) where the file's axes are not the checkpoint's."""
        hips = self.roles.joints["hips"]
        turn = rot.multiply(self.facing(content), rot.conjugate(self.facing(out)))
        parent = int(self.skeleton.parents[hips])
        q = out.rotations if in_place else out.rotations.copy()
        if parent >= 0:  # the joints above the hips keep their rotations: their world is the content's
            w_p = chain_kinematics(content, [parent])[0][:, parent]
            turn = rot.multiply(rot.multiply(rot.conjugate(w_p), turn), w_p)
        q[:, hips] = rot.normalize(rot.multiply(turn, q[:, hips]))
        return out if in_place else out.copy(rotations=q)

    def paired(self) -> dict[int, int]:
        """File chain joint -> checkpoint joint, for the joints mapped one to one both ways: ``onto``
        gives the checkpoint joint the world rotation of that file joint alone, ``back`` gives the
        file joint the change of that checkpoint joint alone (``_along`` reads one joint, not two
        slerped), and ``onto`` kept it (not given the training twist, ``untwist``). Computed once
        per ``untwist``."""
        if self._paired is not None and self._paired[0] == self.untwist:
            return self._paired[1]
        onto_from, back_from = self._sources()
        paired = {f: c for f, c in back_from.items() if c is not None and onto_from.get(c) == f and c not in self.untwist}
        self._paired = (self.untwist, paired)
        return paired

    def _back_turns(self, files: list[int]) -> np.ndarray:
        """``(n, 4, 4)`` per file joint ``f`` of ``files`` (``paired``): the matrix of ``G -> u^-1 G
        Fc Ff^-1``, its checkpoint joint's world rotation ``G`` turned back into the file joint's,
        the inverse of ``onto``'s ``u W Ff Fc^-1``."""
        paired = self.paired()
        fc = np.stack([self.frames_c[paired[f]] for f in files]) if files else np.zeros((0, 4))
        ff = np.stack([self.frames_f[f] for f in files]) if files else np.zeros((0, 4))
        return pq.left_matrices(rot.conjugate(self.u)) @ pq.right_matrices(rot.conjugate(ff)) @ pq.right_matrices(fc)

    def _changed_locals(self, new: dict[int, np.ndarray], world: np.ndarray, out: np.ndarray, write) -> None:
        """The local rotations of the file's chain joints ``write`` for their new world rotations
        ``new`` (joint -> planar ``(4, T)``, theirs and those of their parents that are chain
        joints), written into ``out (T, J, 4)``. Chains are unbroken paths from the hips, so the other
        joints a chain needs are the hips' ancestors (a root above them), whose world rotation
        ``world (4, J, T)`` (``_file_world``) does not change."""
        write = np.asarray(write, dtype=np.int64)
        parents = self.skeleton.parents[write]
        ours = np.stack([new[int(j)] for j in write], axis=1)
        above = np.empty_like(ours)
        for k, p in enumerate(parents.tolist()):
            if p >= 0:
                above[:, k] = new[p] if p in new else world[:, p]
        out[:, write] = pq.normalize(_below(above, ours, parents < 0)).transpose(2, 1, 0)

    def _in_file_axes(self, d: np.ndarray) -> np.ndarray:
        """``u^-1 d u`` of planar world changes ``d (4, n, T)``: the checkpoint's axes turned into
        the file's, the vector part times ``u``'s matrix (the product ``v @ R`` of the interleaved
        layout, here ``R^T @ v`` on the planes: one matrix product, whose bits numpy's BLAS gives
        alike)."""
        out = np.empty_like(d)
        out[0] = d[0]
        out[1:] = (rot.to_matrix(self.u).T @ d[1:].reshape(3, -1)).reshape(d[1:].shape)
        return out

    def facing(self, motion: Motion) -> np.ndarray:
        """The file's heading ``(T, 4)``: the twist about its up axis of its hips' orientation, read
        as the checkpoint reads its own hips (so ``back`` keeps it exactly, as the model keeps the
        checkpoint's)."""
        hips = self.roles.joints["hips"]
        g = chain_kinematics(motion, [hips])[0][:, hips]
        m = rot.multiply(rot.multiply(self.frames_f[hips], rot.conjugate(self.frames_c[self.ck_roles.joints["hips"]])),
                         self.u)
        q = rot.multiply(g, m)
        twist = np.concatenate([q[:, :1], (q[:, 1:] @ self.up)[:, None] * self.up], axis=-1)
        return rot.normalize(twist * np.where(twist[:, :1] < 0, -1.0, 1.0))

    def typical_knees(self) -> np.ndarray:
        """``(J, 4)`` local rotations on the file's skeleton, the identity but at the knees: the
        checkpoint's training-mean knee rotation (``fill``) carried into each of the file's thighs'
        frames (``frames_f`` and ``frames_c`` of the thighs), so that its hinge axis is where the
        checkpoint's knee bends, in the file's joint coordinates. The foot lock turns the knees about
        it, as it turns the checkpoint's own about the training data's (``pipeline.lock_outputs``):
        the same motion is locked alike on any skeleton."""
        out = np.tile(_IDENT, (self.skeleton.n_joints, 1))
        for side in SIDES:
            c_thigh, c_knee = (self.ck_roles.joints[f"{side}_{r}"] for r in ("upper_leg", "lower_leg"))
            f_thigh, f_knee = (self.roles.joints[f"{side}_{r}"] for r in ("upper_leg", "lower_leg"))
            m = rot.multiply(self.frames_f[f_thigh], rot.conjugate(self.frames_c[c_thigh]))
            out[f_knee] = rot.multiply(rot.multiply(m, self.fill[c_knee]), rot.conjugate(m))
        return out

    def _file_deltas(self, d_c: dict[int, np.ndarray], pairs: list[tuple[str, str]]) -> dict[int, np.ndarray]:
        """World change, planar ``(4, T)``, per file chain joint, from the checkpoint's ``d_c``
        (joint -> ``(4, T)``, its chain joints and the joints they hang from) along ``pairs``
        (``_pairs``)."""
        out: dict[int, np.ndarray] = {}
        for chain, kind in pairs:
            c_joints, f_joints = self.ck_roles.chains[chain], self.roles.chains[chain]
            base_c = _base(self.ck_roles, chain, d_c)
            for f, d in zip(f_joints, _along(c_joints, d_c, base_c, self._picks()[chain][1])):
                out[f] = d
        return out


def _rotations_of(sk: Skeleton, new: np.ndarray, joints: list[int], local: np.ndarray) -> np.ndarray:
    """Local rotations ``(T, J, 4)``: ``local``, but for ``joints``, whose world rotations become
    ``new[:, joints]`` (``new (T, J, 4)``: the world rotations, the other joints' as they were):
    each of them relative to its parent's world rotation in ``new``."""
    out = local.copy()
    js = np.asarray(joints, dtype=np.int64)
    if not len(js):
        return out
    ps = sk.parents[js]
    below = ps >= 0
    vals = new[:, js].copy()  # a root's local rotation is its world rotation
    vals[:, below] = rot.multiply(rot.conjugate(new[:, ps[below]]), new[:, js[below]])
    out[:, js] = rot.normalize(vals)
    return out


def _local_turns(rig: Rig, cols: list[int], files: list[int]) -> np.ndarray:
    """``(n, 4, 4)``: per checkpoint joint ``c`` of ``cols`` (parent ``p``) and the file joint ``f`` of
    ``files`` whose world rotation it takes (parent ``fp``, whose ``p`` takes), the matrix of its
    local rotation from ``f``'s: ``q -> Fc_p Ff_fp^-1 q Ff_f Fc_c^-1`` (``Rig._onto_plan``)."""
    if not len(cols):
        return np.zeros((0, 4, 4))
    ps = rig.ck_skeleton.parents[cols]
    fps = rig.skeleton.parents[files]
    stack = lambda frames, js: np.stack([frames[int(j)] for j in js])  # noqa: E731
    a = rot.multiply(stack(rig.frames_c, ps), rot.conjugate(stack(rig.frames_f, fps)))
    b = rot.multiply(stack(rig.frames_f, files), rot.conjugate(stack(rig.frames_c, cols)))
    return pq.left_matrices(a) @ pq.right_matrices(b)


def _rest_turns(frames_c: dict[int, np.ndarray], joints) -> np.ndarray:
    """``(n, 4, 4)``: per joint of ``joints`` the matrix (``planar.transform``) of the product by
    the inverse of its checkpoint rest bone frame ``frames_c[j]``, on the right."""
    return pq.right_matrices(rot.conjugate(np.stack([frames_c[j] for j in joints])))
