"""Retargeting onto a checkpoint's skeleton and back.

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

import functools
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from .. import rotations as rot
from ..legik import knee_hinge
from ..motion import Motion, Skeleton, _levels, chain_kinematics, forward_kinematics
from .. import planar as pq
from .axes import Axes, axes_step, find_axes, leg_joints, legs_step, rest_positions, world_axes
from .frames import bone_frames, reference_pose
from .roles import CHAINS, SIDES, RigError, Roles, find_roles

_IDENT = np.array([1.0, 0.0, 0.0, 0.0])
SPAN = 1024  # frames mapped at a time, so that a span's arrays stay in the cache (all per frame: the same bits)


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
    _pose: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)
    _paired: tuple[tuple[int, ...], dict[int, int]] | None = field(default=None, repr=False, compare=False)
    _plan: tuple | None = field(default=None, repr=False, compare=False)
    _from: tuple[dict, dict] | None = field(default=None, repr=False, compare=False)
    _key: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def skeleton(self) -> Skeleton:
        return self.roles.skeleton

    @property
    def world_axes(self) -> Axes:
        """``axes`` with ``up`` the file's world up (``up``), as its motion stands: a rest pose may
        stand along another axis than the takes do (a Y-up rest under a Z-up world)."""
        return replace(self.axes, up=np.asarray(self.up, dtype=float))

    def onto(self, motion: Motion) -> Motion:
        """``motion`` (on the file's skeleton) on the checkpoint's skeleton, ``SPAN`` frames at a time.

        A joint whose target and its parent's come from a file joint and that joint's parent alone
        (``_onto_plan``) has the local rotation of the file joint between the constants of both:
        ``Fc_p Ff_p^-1 q Ff Fc^-1``, one matrix product, the same to rounding as from the world
        rotations (``_targets``, then ``_locals``), which the other joints take."""
        hips = self.roles.joints["hips"]
        ck_sk = self.ck_skeleton
        direct, files, turns, chains, write = self._onto_plan()
        world = self._file_world(motion.rotations, joints=self._read(self._pairs(chains)))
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
        need = set(write) | {int(sk_c.parents[c]) for c in write}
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
            frames += _along(f_joints, values, _base(self.roles, chain, values), len(c_joints), kind)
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
            self._key = (chains(self.ck_roles), chains(self.roles), np.asarray(self.skeleton.parents, np.int64).tobytes())
            self._from = _chain_sources(*self._key)
        return self._from

    def back(self, content: Motion, ck_in: Motion, ck_out: Motion) -> Motion:
        """``content`` with the change from ``ck_in`` (``onto(content)``) to ``ck_out`` (both on the
        checkpoint's skeleton, frame by frame) applied to its own joints.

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
        return content.copy(rotations=out)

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
        g = forward_kinematics(motion, [hips])[0][:, hips]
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
            for f, d in zip(f_joints, _along(c_joints, d_c, base_c, len(f_joints), kind)):
                out[f] = d
        return out


def world_by_joint(rotations: np.ndarray, parents: np.ndarray, need: np.ndarray | None = None,
                   world: np.ndarray | None = None, known: np.ndarray | None = None) -> np.ndarray:
    """World rotations ``(4, J, T)``, planar (``msxfer.planar``), of local ``rotations (T, J, 4)``
    (parents before children); with ``need (J,)`` bool (a joint's ancestors with it), of those
    joints only (the others are left unset); with ``world`` whose rows ``known (J,)`` (ancestors
    too) hold theirs already, the others computed into it. One product per depth (the same bits
    as one per joint)."""
    n, t = rotations.shape[1], len(rotations)
    todo = np.ones(n, dtype=bool) if need is None else need.copy()
    if known is not None:
        todo &= ~known
    rows = np.flatnonzero(todo)
    local = np.empty((4, n, t), dtype=rotations.dtype)
    if len(rows) == n:  # one pass: picking joints then copies rows
        local[:] = rotations.transpose(2, 1, 0)
    else:
        local[:, rows] = np.take(rotations, rows, axis=1).transpose(2, 1, 0)
    world = np.empty_like(local) if world is None else world
    for level in _levels(tuple(int(p) for p in parents)):
        js = level[todo[level]]
        if not len(js):
            continue
        ps = parents[js]
        # the roots first
        world[:, js] = pq.pick(local, js) if ps[0] < 0 else pq.multiply(pq.pick(world, ps), pq.pick(local, js))
    return world


def _read_only(a: np.ndarray) -> np.ndarray:
    """A view of ``a`` that cannot be written to."""
    v = a.view()
    v.flags.writeable = False
    return v


def _world_positions(world: np.ndarray, translations: np.ndarray, parents: np.ndarray, joints) -> np.ndarray:
    """World positions ``(T, J, 3)`` of ``joints`` and their ancestors (the others unset), from the
    world rotations ``world (4, J, T)`` (planar) of those ancestors and the local ``translations
    (T, J, 3)``: ``chain_kinematics``'s sums of rotated offsets, one depth at a time, on planes
    (the same bits)."""
    need = _ancestry(parents, joints)
    at = np.flatnonzero(need)
    column = np.full(len(parents), -1)
    column[at] = np.arange(len(at))
    v = np.ascontiguousarray(translations[:, at].transpose(2, 1, 0))  # (3, n, T)
    pos = np.empty_like(v)
    for level in _levels(tuple(int(p) for p in parents)):
        js = level[need[level]]
        if not len(js):
            continue
        ps = parents[js]
        if ps[0] < 0:  # the roots
            pos[:, column[js]] = v[:, column[js]]
        else:
            pos[:, column[js]] = pq.pick(pos, column[ps]) + pq.rotate(pq.pick(world, ps), pq.pick(v, column[js]))
    out = np.empty(translations.shape)
    out[:, at] = pos.transpose(2, 1, 0)
    return out


def _positions(motion: Motion, j: int) -> np.ndarray:
    """World positions ``(T, 3)`` of joint ``j``: a root's are its translations, as
    ``chain_kinematics`` gives them."""
    if motion.skeleton.parents[j] < 0:
        return motion.translations[:, j]
    return chain_kinematics(motion, [j], rotations=False)[1][:, j]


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


def _ancestry(parents: np.ndarray, joints) -> np.ndarray:
    """``(J,)`` bool: ``joints`` and their ancestors."""
    need = np.zeros(len(parents), dtype=bool)
    for j in joints:
        while j >= 0 and not need[j]:
            need[j] = True
            j = int(parents[j])
    return need


def _base(roles: Roles, chain: str, values: dict[int, np.ndarray]) -> np.ndarray | None:
    """The value at the joint a chain hangs from (the hips for the spine), if it has one."""
    joints = roles.chains[chain]
    return values.get(int(roles.skeleton.parents[joints[0]])) if joints else None


def _along(src: tuple[int, ...], values: dict[int, np.ndarray], base: np.ndarray | None, m: int,
           kind: str) -> list[np.ndarray]:
    """``m`` rotations, planar ``(4, T)``, spread along a chain of ``n = len(src)`` joints with
    ``values`` (planar too).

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
            out.append(pq.slerp(lo_value, values[src[hi - 1]], w))
    return out


_PLANS: dict = {}  # ``Rig._onto_plan`` per pair of skeletons, untwist and rest frames


@functools.lru_cache(maxsize=64)
def _chain_sources(ck_chains: tuple, file_chains: tuple, file_parents: bytes
                   ) -> tuple[dict[int, int | None], dict[int, int | None]]:
    """``Rig._sources`` of two skeletons' chains (``(chain, joints)`` in ``CHAINS`` order) and the
    file's parents (read-only: shared by every rig of the pair). ``onto`` reads a value at a file
    chain's base when the joint it hangs from is a chain joint (``_base``)."""
    parents = np.frombuffer(file_parents, dtype=np.int64)
    ck, fl = dict(ck_chains), dict(file_chains)
    in_chain = {j for joints in fl.values() for j in joints}
    onto_from, back_from = {}, {}
    for chain, _, kind, _ in CHAINS:
        c_joints, f_joints = ck[chain], fl[chain]
        if not (c_joints and f_joints):
            continue
        has_base = int(parents[f_joints[0]]) in in_chain
        onto_from.update(zip(c_joints, _single(f_joints, len(c_joints), kind, has_base)))
        back_from.update(zip(f_joints, _single(c_joints, len(f_joints), kind, True)))
    return MappingProxyType(onto_from), MappingProxyType(back_from)


def _single(src: tuple[int, ...], m: int, kind: str, has_base: bool) -> list[int | None]:
    """Per rotation ``_along`` spreads over ``m`` from a chain ``src``: the one joint it reads, or
    None where it slerps two (``has_base``: whether a value is given at the chain's base)."""
    if kind == "segment":
        return [src[0]] * m
    n, out = len(src), []
    for k in range(m):
        num = (k + 1) * n
        hi = -(-num // m)
        w = (num - (hi - 1) * m) / m
        out.append(src[hi - 1] if w >= 1.0 or (hi < 2 and not has_base) else None)
    return out


def _locals(sk: Skeleton, cols: np.ndarray, target: np.ndarray, fill: np.ndarray, out: np.ndarray,
            write: np.ndarray | None = None, roles: np.ndarray | None = None) -> None:
    """Local rotations giving the joints ``write (m,)`` of ``cols (n,)`` (all of them by default) the
    world rotations ``target (4, n, T)`` (planar) of theirs, and the joints no role holds (``roles
    (J,)`` bool, by default ``cols``) the local rotations ``fill (J, 4)``, normalised, written into
    ``out (T, J, 4)``.

    The world rotations of the filled joints that a written joint hangs from come one depth at a
    time (a child of a filled joint needs its parent's); then every written joint's local rotation
    is one product. A filled joint's rotation is the same on every frame: normalised once."""
    write = cols if write is None else write
    given = np.zeros(sk.n_joints, dtype=bool)
    given[cols] = True
    filled = ~given if roles is None else ~roles
    ps = sk.parents[write]
    above = _ancestry(sk.parents, ps[ps >= 0]) & ~given  # the filled joints whose world rotation is read
    fill = pq.planar(fill)[:, :, None]  # (4, J, 1)
    world = np.empty((4, sk.n_joints, len(out)))
    world[:, cols] = target
    for level in _levels(tuple(int(p) for p in sk.parents)):
        rest = level[above[level]]
        if len(rest):
            pr = sk.parents[rest]
            world[:, rest] = fill[:, rest] if pr[0] < 0 else pq.multiply(pq.pick(world, pr), pq.pick(fill, rest))
    out[:, filled] = pq.interleaved(pq.normalize(fill[:, filled, 0]))
    if len(write):
        out[:, write] = pq.normalize(_below(pq.pick(world, np.maximum(ps, 0)), pq.pick(world, write),
                                            ps < 0)).transpose(2, 1, 0)


def _below(parent: np.ndarray, world: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """Local rotations ``conj(parent) * world``, planar ``(4, n, T)``, of joints with world rotations
    ``world`` whose parents have ``parent``; for the roots (``roots (n,)`` bool, their ``parent``
    rows not read) their world rotations."""
    inner = np.flatnonzero(~roots)
    if len(inner) == len(roots):
        return pq.multiply(pq.conjugate(parent), world)
    out = world.copy()
    out[:, inner] = pq.multiply(pq.conjugate(pq.pick(parent, inner)), pq.pick(world, inner))
    return out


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
    joints = sorted({j["hips"], j["head"]} | {j[f"{s}_{r}"] for s in SIDES for r in ("upper_leg", "foot")})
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
                 ) -> tuple[Roles, Axes, dict[int, np.ndarray], str]:
    """The file's side of the fit that its skeleton and reference pose fix: roles, axes, per chain
    joint its bone frame in joint coordinates, and which pose (``choose_reference``)."""
    g, p, axes, ref = choose_reference(motion, roles, name, check_upright)
    phi_f = bone_frames(roles, p, axes.body_left, axes.body_forward)
    joints = list(phi_f)  # one product for all (the same bits as one per joint)
    q = rot.multiply(rot.conjugate(g[joints]), np.stack([phi_f[j] for j in joints]))
    return roles, axes, dict(zip(joints, q)), ref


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
        roles, axes, frames_f, ref = _file_frames(Motion(sk, np.zeros((0, sk.n_joints, 4)), np.zeros((0, sk.n_joints, 3)),
                                                         1.0), find_roles(sk), "file", True)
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
            name: str = "file") -> Rig:
    """The mapping of ``motion``'s skeleton onto ``ck_skeleton``; ``fill (Jc, 4)`` the local
    rotations of checkpoint joints the file lacks (its training mean). ``RigError`` when the
    file's roles cannot be found; a joint map skips the check that the body stands."""
    ck_roles, ck_axes, frames_c = _checkpoint_side(*skeleton_key(ck_skeleton))
    standing = None if joint_map else _standing_rest(*skeleton_key(motion.skeleton))
    if standing is not None:
        roles, axes, frames_f = standing
        roles, frames_f, ref = replace(roles, skeleton=motion.skeleton), dict(frames_f), "rest pose"
    else:
        roles = find_roles(motion.skeleton, joint_map, name)
        roles, axes, frames_f, ref = _file_frames(motion, roles, name, check_upright=not joint_map)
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
    rig = Rig(roles, ck_roles, axes, ck_axes, u, ck_axes.leg / axes.leg, frames_f, dict(frames_c), fill, ref, up,
              ck_skeleton, _pose=(q.copy(), world, chain))
    local = forearm_locals(rig, q)
    if align_hinges(rig, local):  # the arms' checkpoint frames turned: the forearms read anew
        local = forearm_locals(rig, q)
    untwist_forearms(rig, local)
    return rig


def forearm_locals(rig: Rig, rotations: np.ndarray) -> np.ndarray:
    """``(2, T, 4)``: the left and right checkpoint forearms' local rotations as ``onto`` gives them
    (before ``untwist``), from the file's local ``rotations (T, J, 4)``: where the forearm and its
    upper arm each take one file joint, the forearm's and its parent's, the constants' product
    with the file forearm's local rotation (``Rig._onto_plan``); else the upper arm's target
    inverted times the forearm's (``Rig.posed`` of the arms alone), normalised as ``_locals`` does.
    The fit reads only these, so it maps the arms alone, not the whole body (twice). A forearm's
    parent is its upper arm chain's last joint: chains are unbroken paths and both are required
    roles. Read afresh after ``align_hinges`` turns the arms' ``frames_c``."""
    fore = [rig.ck_roles.joints[f"{side}_forearm"] for side in SIDES]
    ups = [int(rig.ck_skeleton.parents[c]) for c in fore]
    plan_c, plan_f, plan_turns, _, _ = rig._onto_plan()
    at = {int(c): i for i, c in enumerate(plan_c)}
    direct = [k for k, c in enumerate(fore) if c in at]
    out = [None, None]
    if direct:
        rows = [at[fore[k]] for k in direct]
        local = plan_turns[rows] @ rotations[:, plan_f[rows]].transpose(1, 2, 0)  # (n, 4, T)
        for i, k in enumerate(direct):
            out[k] = pq.interleaved(pq.normalize(local[i]))
    for k in set(range(len(SIDES))) - set(direct):
        c, p = fore[k], ups[k]
        cols, posed = rig.posed(rotations, (f"{SIDES[k]}_upper_arm", f"{SIDES[k]}_forearm"))
        at = {int(j): i for i, j in enumerate(cols)}
        t = pq.transform(_rest_turns(rig.frames_c, [p, c]), pq.pick(posed, [at[p], at[c]]))
        out[k] = pq.interleaved(pq.normalize(pq.multiply(pq.conjugate(t[:, 0]), t[:, 1])))
    return np.stack(out)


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

