"""World rotations and positions of some of a skeleton's joints (and their ancestors), and local
rotations from world ones, planar (``msxfer.planar``): the forward kinematics the fit, ``Rig.onto``
and ``Rig.back`` read and its inverse, one depth at a time (the same bits as one joint at a time)."""
from __future__ import annotations

import numpy as np

from .. import planar as pq
from ..motion import Motion, Skeleton, _levels, chain_kinematics, forward_kinematics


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


def _ancestry(parents: np.ndarray, joints) -> np.ndarray:
    """``(J,)`` bool: ``joints`` and their ancestors."""
    need = np.zeros(len(parents), dtype=bool)
    for j in joints:
        while j >= 0 and not need[j]:
            need[j] = True
            j = int(parents[j])
    return need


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


def sampled_frames(t: int, most: int) -> np.ndarray:
    """Up to ``most`` of ``t`` frames' indices, spread evenly, first and last included."""
    return np.unique(np.linspace(0, max(t - 1, 0), min(t, most)).round().astype(int))


def sampled_kinematics(motion: Motion, most: int, joints=None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``(N, J, 4)`` and positions ``(N, J, 3)`` of up to ``most`` frames of ``motion``
    spread evenly over it, first and last included: what the fit reads of a clip's motion; of
    ``joints`` and their ancestors only when given (``forward_kinematics``)."""
    frames = sampled_frames(motion.n_frames, most)
    return forward_kinematics(motion.copy(rotations=motion.rotations[frames], translations=motion.translations[frames]),
                              joints)
