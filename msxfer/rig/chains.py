"""Values read along a chain of another length (three spine joints read for two): which joint each
joint of one chain reads on the other, by where along the chain it sits, and the pairs that gives
(the mapping's shortcuts)."""
from __future__ import annotations

import functools
from types import MappingProxyType

import numpy as np

from .. import planar as pq
from .roles import CHAINS, Roles


def _base(roles: Roles, chain: str, values: dict[int, np.ndarray]) -> np.ndarray | None:
    """The value at the joint a chain hangs from (the hips for the spine), if it has one."""
    joints = roles.chains[chain]
    return values.get(int(roles.skeleton.parents[joints[0]])) if joints else None


def _along(src: tuple[int, ...], values: dict[int, np.ndarray], base: np.ndarray | None,
           picks: tuple[int, ...]) -> list[np.ndarray]:
    """Rotations, planar ``(4, T)``, spread along a chain of joints ``src`` with ``values``
    (planar too): per position its pick (``chain_picks``), the value of ``src[pick]``, or of the
    joint the chain hangs from (``base``) for -1 (the first joint's where it has none)."""
    return [base if k < 0 and base is not None else values[src[max(k, 0)]] for k in picks]


def chain_arcs(offsets: np.ndarray, joints: tuple[int, ...]) -> tuple[float, ...]:
    """Where each joint of a chain sits along it: the rest bone lengths from the joint the chain
    hangs from, summed (the same on any rig of one body: positions, not axes)."""
    return tuple(np.cumsum([float(np.linalg.norm(offsets[j])) for j in joints]).tolist())


def chain_picks(src: tuple[float, ...], dst: tuple[float, ...], kind: str) -> tuple[int, ...]:
    """Which joint of a chain with arcs ``src`` (``chain_arcs``) each joint of a chain with arcs
    ``dst`` reads: a limb segment its first joint; a bend chain, at each joint of ``dst``, the
    joint of ``src`` whose bone holds the middle of that joint's bone (the last joint: the last),
    both chains' lengths made 1, -1 for the bone below the first joint. A point on a bone
    moves with that bone: an extra joint along a bone reads that bone's joint, and equal chains
    map one to one. Chains of no length are read by count, the k-th of ``m`` at ``(k+1) n / m``."""
    n, m = len(src), len(dst)
    if kind == "segment":
        return (0,) * m
    if src[-1] <= 0 or dst[-1] <= 0:
        return tuple(-(-((k + 1) * n) // m) - 1 for k in range(m))
    b = np.asarray(src) / src[-1]
    a = np.asarray(dst) / dst[-1]
    mids = (a[:-1] + a[1:]) / 2  # a middle on a joint of src belongs to the bone that ends there
    return tuple(int(np.searchsorted(b, x - 1e-9, side="left")) - 1 for x in mids) + (n - 1,)


@functools.lru_cache(maxsize=64)
def _chain_sources(ck_chains: tuple, file_chains: tuple, picks: tuple
                   ) -> tuple[dict[int, int | None], dict[int, int | None]]:
    """``Rig._sources`` of two skeletons' chains (``(chain, joints)`` in ``CHAINS`` order) and their
    picks (``(chain, onto picks, back picks)``, ``chain_picks``), read-only: shared by every rig of
    the pair. A pick of -1 reads the joint a chain hangs from: no single joint of the chain."""
    ck, fl, pk = dict(ck_chains), dict(file_chains), {c: (o, b) for c, o, b in picks}
    onto_from, back_from = {}, {}
    for chain, _, kind, _ in CHAINS:
        c_joints, f_joints = ck[chain], fl[chain]
        if not (c_joints and f_joints):
            continue
        onto, back = pk[chain]
        onto_from.update({c: _one(f_joints, k) for c, k in zip(c_joints, onto)})
        back_from.update({f: _one(c_joints, k) for f, k in zip(f_joints, back)})
    return MappingProxyType(onto_from), MappingProxyType(back_from)


def _one(joints: tuple[int, ...], k: int) -> int | None:
    """The joint a pick reads alone, None for the joint below the chain."""
    return joints[k] if k >= 0 else None
