"""Values spread along a chain of another length (three spine joints read for two), and which one
joint each value reads where it reads one (the pairs the mapping's shortcuts take)."""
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
