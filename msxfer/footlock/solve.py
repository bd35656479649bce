"""One pass of the foot lock: one clip, or several with one hierarchy laid one after another.

``lock_pass`` plans each leg (its knee's hinge, its ankle's targets from the content's contacts,
``contacts.follow``, the frames to solve), solves the two-bone IK of all legs' frames together in
batches of ``IK_BLOCK`` frames (``legik.solve_legs``), turns the feet whose toes are planted
(``_hold_toes``, ``legik.turn_feet``) and counts what was done per clip (``_infos``). Legs that share
no joint with another's chain are solved together; a leg carried by an earlier one's joints is
solved after the tracks are computed anew. Every step is per frame or per contact segment, so each
clip gets the bits of a pass of its own.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import rotations as rot
from ..legik import leg_reach, solve_legs, turn_feet
from ..motion import Motion, chain_kinematics, chain_kinematics_many
from .contacts import Clips, contact_mask, contact_runs, follow
from .legs import Leg, ancestors

IK_BLOCK = 4096  # frames solved at a time (memory on long takes, not results)


def lock_pass(output: Motion, content: Motion, legs: list[Leg], skipped: dict, hinges: list, up, scale,
              blend: float, in_place: bool, clips: Clips | None) -> tuple[np.ndarray, list[dict]]:
    """``footlock.lock_feet``'s work on one clip, or on several one after another (``clips``; ``scale``, the
    body height, then per frame). ``hinges``: per leg its knee's hinge, ``(3,)`` or per frame
    ``(T, 3)``, or None (the leg is skipped). Returns the new rotations and each clip's info."""
    chains = [j for leg in legs for j in (leg.ankle, leg.toe) if j is not None]  # and their ancestors
    (_, content_pos), (world_rot, world_pos) = chain_kinematics_many([content, output], chains, [False, True])
    parents, names = output.skeleton.parents, output.skeleton.names
    rotations = output.rotations if in_place else output.rotations.copy()
    posed = _posed(output, rotations)
    hinge_of = {leg.knee: h for leg, h in zip(legs, hinges)}
    skipped = dict(skipped)
    # legs that share no joint with another's chain are solved together (row by row: the same bits)
    groups = [legs] if _independent(legs, parents) else [[leg] for leg in legs]
    changed: set[int] = set()  # joints changed since the tracks were computed
    done, solved = 0, []
    for group in groups:
        if done and _moved_by(legs[:done], group[0], parents):  # an earlier leg carries this one
            world_rot, world_pos = chain_kinematics(posed, chains)
            changed = set()
        plans = []
        for leg in group:
            hinge = hinge_of[leg.knee]
            if hinge is None:
                skipped[leg.label] = (f"{names[leg.knee]}: the knee hardly bends, so its hinge axis is "
                                      "unknown (the feet are left as they are)")
                continue
            feet = [leg.ankle] if leg.toe is None else [leg.ankle, leg.toe]
            contact = contact_mask(content_pos[:, feet], content.fps, scale, up=up, clips=clips).any(axis=1)
            # the ankle's goals kept within what the IK can reach from the hip (less a hair)
            reach = (world_pos[:, leg.hip], (1.0 - 1e-6) * leg_reach(
                world_pos[:, leg.hip], world_pos[:, leg.knee], world_pos[:, leg.ankle], world_rot[:, leg.hip], hinge))
            target, f = follow(contact, world_pos[:, leg.ankle], content_pos[:, leg.ankle], output.frame_time,
                               blend, scale, reach, clips)
            plans.append(_Plan(leg, hinge, target, f, contact, np.zeros(len(f), dtype=bool)))
        _solve(rotations, world_rot, world_pos, parents, plans)
        # a toe's chain is the tracks' but for its leg's IK frames, unless an earlier leg moved a joint of it
        toes = [(p, _leg_pose(world_rot, world_pos, posed, p.leg, p.frames)
                 if not changed.intersection([p.leg.toe, *ancestors(parents, p.leg.toe)]) else None)
                for p in plans if p.leg.toe is not None]
        _hold_toes(toes, posed, content_pos, scale, blend, rotations, up, clips)
        changed |= {j for leg in group for j in (leg.hip, leg.knee, leg.ankle)}
        done += len(group)
        solved += plans
    return rotations, _infos(solved, skipped, names, clips or Clips.of([output.n_frames]))


def _infos(plans: list, skipped: dict, names, clips: Clips) -> list[dict]:
    """Each clip's info (``footlock.lock_feet``'s) from the plans of its pass."""
    counts = {}
    for p in plans:
        counts[p.leg.label] = (clips.sums(p.contact), clips.counts(contact_runs(p.contact, clips)[0]),
                               clips.counts(p.frames), clips.counts(p.frames[p.unreachable]),
                               None if p.toe_frames is None else clips.counts(p.toe_frames))
    infos = []
    for i in range(len(clips.starts)):
        legs = {}
        for p in plans:
            contact, segments, changed, unreachable, toes = (None if c is None else int(c[i])
                                                           for c in counts[p.leg.label])
            legs[p.leg.label] = dict(hip=names[p.leg.hip], knee=names[p.leg.knee], ankle=names[p.leg.ankle],
                                     toe=None if p.leg.toe is None else names[p.leg.toe], contact_frames=contact,
                                     segments=segments, changed_frames=changed, unreachable_frames=unreachable)
            if toes is not None:
                legs[p.leg.label]["toe_frames"] = toes
        info: dict = {"legs": legs, "skipped": dict(skipped)}
        if not legs:
            info["reason"] = "no usable leg: " + "; ".join(skipped.values())
        elif not any(e["contact_frames"] for e in legs.values()):
            info["reason"] = "no foot contact in the content"
        infos.append(info)
    return infos


def _posed(motion: Motion, rotations: np.ndarray) -> Motion:
    """``motion`` with ``rotations`` (T, J, 4), sharing its arrays: for reading poses only (a copy of
    a 10-minute take is 120 MB)."""
    return Motion(motion.skeleton, rotations, motion.translations, motion.frame_time)


@dataclass
class _Plan:
    """One leg's lock: its knee's hinge, its ankle's targets ``(T, 3)``, the frames to solve, the
    content's contact frames ``(T,)``, which of the frames solved were out of reach, and the frames
    its foot was turned (``_hold_toes``; None without a toe)."""

    leg: Leg
    hinge: np.ndarray
    target: np.ndarray
    frames: np.ndarray
    contact: np.ndarray
    unreachable: np.ndarray
    toe_frames: np.ndarray | None = None


def _independent(legs: list[Leg], parents: np.ndarray) -> bool:
    """Whether no leg's hip, knee or ankle is in another leg's chain (its end and the joints above):
    then each leg's lock reads nothing another's changes, and all can be solved at once."""
    chains = [{end, *ancestors(parents, end)} for end in (leg.ankle if leg.toe is None else leg.toe for leg in legs)]
    return not any(j in chains[k] for i, leg in enumerate(legs) for k in range(len(legs)) if k != i
                   for j in (leg.hip, leg.knee, leg.ankle))


def _batches(pieces: list[tuple]):
    """``(item, frames)`` pieces cut into runs of at most ``IK_BLOCK`` frames, grouped into batches
    of at most that many (a short clip's legs go in one batch). Yields lists of ``(item, frames of
    the run, the run's place in its piece, its place in the batch)``."""
    batch, n = [], 0
    for item, f in pieces:
        for a in range(0, len(f), IK_BLOCK):
            fb = f[a:a + IK_BLOCK]
            if batch and n + len(fb) > IK_BLOCK:
                yield batch
                batch, n = [], 0
            batch.append((item, fb, slice(a, a + len(fb)), slice(n, n + len(fb))))
            n += len(fb)
    if batch:
        yield batch


def _solve(rotations: np.ndarray, world_rot, world_pos, parents: np.ndarray, plans: list[_Plan]) -> None:
    """Two-bone IK (``legik.solve_legs``) on every plan's frames, the rows of all legs together in
    batches of about ``IK_BLOCK`` frames (each row is solved alone, so the bits are those of a leg's
    one call), written into ``rotations``; marks the frames out of reach in each plan."""
    for batch in _batches([(p, p.frames) for p in plans if len(p.frames)]):
        def rows(tracks, joint):
            return np.concatenate([tracks[fb, joint(p.leg)] for p, fb, _, _ in batch])

        new, unreachable = solve_legs(
            rows(world_pos, lambda leg: leg.hip), rows(world_pos, lambda leg: leg.knee),
            rows(world_pos, lambda leg: leg.ankle), rows(world_rot, lambda leg: parents[leg.hip]),
            rows(world_rot, lambda leg: leg.hip), rows(world_rot, lambda leg: leg.knee),
            rows(world_rot, lambda leg: leg.ankle), np.concatenate([p.target[fb] for p, fb, _, _ in batch]),
            np.concatenate([np.broadcast_to(p.hinge, (len(fb), 3)) if p.hinge.ndim == 1 else p.hinge[fb]
                            for p, fb, _, _ in batch]))
        for p, fb, run, at in batch:
            hip, knee, ankle = (q[at] for q in new)  # the knee's and ankle's relative to the hip and knee
            knee = _below(rotations[fb], parents, p.leg.hip, p.leg.knee, knee)
            ankle = _below(rotations[fb], parents, p.leg.knee, p.leg.ankle, ankle)
            for j, q in zip((p.leg.hip, p.leg.knee, p.leg.ankle), (hip, knee, ankle)):
                rotations[fb, j] = q
            p.unreachable[run] = unreachable[at]


def _below(rotations: np.ndarray, parents: np.ndarray, top: int, j: int, q: np.ndarray) -> np.ndarray:
    """``q (N, 4)``, joint ``j``'s rotation relative to its ancestor ``top``, as its local rotation:
    with the local ``rotations (N, J, 4)`` of the joints between them (a twist joint along the thigh
    or the shin) taken out; ``q`` itself where ``top`` is ``j``'s parent."""
    between = []
    k = int(parents[j])
    while k != top and k >= 0:
        between.append(k)
        k = int(parents[k])
    if not between:
        return q
    above = rotations[:, between[-1]]
    for k in reversed(between[:-1]):
        above = rot.multiply(above, rotations[:, k])
    return rot.normalize(rot.multiply(rot.conjugate(above), q))


def _leg_pose(world_rot, world_pos, posed: Motion, leg: Leg, f: np.ndarray) -> tuple[np.ndarray, ...]:
    """World rotations of ``leg``'s ankle's parent (its knee, or a twist joint below it) and ankle and
    world positions of its ankle and toe ``(T, .)`` in ``posed``, from tracks of the pose before its hip, knee and ankle changed on frames ``f``:
    those frames recomputed from the hip down with ``chain_kinematics``'s products (the same bits)."""
    parents = posed.skeleton.parents
    above = int(parents[leg.ankle])  # the knee, or a twist joint along the shin
    r_above, r_ankle = world_rot[:, above].copy(), world_rot[:, leg.ankle].copy()
    p_ankle, p_toe = world_pos[:, leg.ankle].copy(), world_pos[:, leg.toe].copy()
    parent = int(parents[leg.hip])
    path = [leg.ankle]  # the hip down to the ankle, twist joints between them included
    while path[-1] != leg.hip:
        path.append(int(parents[path[-1]]))
    path = path[::-1]
    for a in range(0, len(f), IK_BLOCK):
        fb = f[a:a + IK_BLOCK]
        q, t = posed.rotations[fb], posed.translations[fb]
        r, p = world_rot[fb, parent], world_pos[fb, parent]
        for j in path:
            p = p + rot.rotate(r, t[:, j])
            r = rot.multiply(r, q[:, j])
            if j == above:
                r_above[fb] = r
        r_ankle[fb], p_ankle[fb] = r, p
        p_toe[fb] = p + rot.rotate(r, t[:, leg.toe])
    return r_above, r_ankle, p_ankle, p_toe


def _hold_toes(toes: list[tuple[_Plan, tuple | None]], output: Motion, content_pos: np.ndarray, scale,
               blend: float, rotations: np.ndarray, up: np.ndarray | None = None, clips: Clips | None = None) -> None:
    """While the content's toe is planted, turn the output's foot (its ankle's world rotation, by
    the shortest arc about the ankle) so that its toe follows the content's toe as the ankle follows
    the content's ankle (``legik.turn_feet``, all legs' rows together); writes the ankles' new local
    rotations into ``rotations`` and each plan's ``toe_frames``. Without this the toe turns with
    the model's foot while the heel lifts. Per plan, ``output``'s world rotations of the ankle's parent
    and the ankle and positions of the ankle and toe (``_leg_pose``), or None to compute them here."""
    pieces = []
    for plan, pose in toes:
        leg = plan.leg
        if pose is None:
            world_rot, world_pos = chain_kinematics(output, [leg.toe])
            above = int(output.skeleton.parents[leg.ankle])  # the knee, or a twist joint along the shin
            pose = world_rot[:, above], world_rot[:, leg.ankle], world_pos[:, leg.ankle], world_pos[:, leg.toe]
        r_above, r_ankle, pa, pt = pose
        contact = contact_mask(content_pos[:, [leg.toe]], output.fps, scale, up=up, clips=clips)[:, 0]
        target, f = follow(contact, pt, content_pos[:, leg.toe], output.frame_time, blend, scale, clips=clips)
        plan.toe_frames = f
        if len(f):
            pieces.append(((leg.ankle, pa[f], pt[f], target[f], r_above[f], r_ankle[f]), f))
    for batch in _batches(pieces):
        pa, pt, goal, r_above, r_ankle = (np.concatenate([item[k][run] for item, _, run, _ in batch]) for k in range(1, 6))
        new = turn_feet(pa, pt, goal, r_above, r_ankle, up)
        for item, fb, _, at in batch:
            rotations[fb, item[0]] = new[at]


def _moved_by(earlier: list[Leg], leg: Leg, parents: np.ndarray) -> bool:
    """Whether a joint of an earlier leg is an ancestor of ``leg``'s hip (its pose then changed)."""
    changed = {j for e in earlier for j in (e.hip, e.knee, e.ankle)}
    return any(p in changed for p in ancestors(parents, leg.hip))
