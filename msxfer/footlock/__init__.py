"""Foot lock: while the content's feet are planted, the output's feet move as the content's do
(two-bone leg IK), so a transfer adds almost no foot sliding.

``lock_feet(output, content)`` is a post-process for a transfer's output (which keeps the content's
frame count, root path and bone lengths but not its joint rotations, so planted feet slide);
``lock_feet_many`` does the same for many outputs, short clips of one skeleton in one pass. Legs are
found by joint name: an ankle (a name with "foot" or "ankle", not "toe"), its parent the knee and
grandparent the hip. Positions are in file units, +Y up.

The parts: ``contacts`` (the project's one definition of a foot contact, ``contact_mask``, which
``evaluation.metrics`` measures sliding with, and the lock's weights and goals), ``legs`` (the legs
found by joint name), ``solve`` (one pass over a clip, or clips laid one after another: the IK and
the toe hold); here, the jobs grouped into passes. The leg IK itself is ``msxfer.legik``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..legik import knee_hinge
from ..motion import Motion, skeleton_height
from . import solve
from .contacts import Clips
from .legs import Leg, find_legs

__all__ = ["LockJob", "lock_feet", "lock_feet_many"]


def lock_feet(output: Motion, content: Motion, blend: float = 0.1, typical: np.ndarray | None = None,
              legs: list[Leg] | None = None, up: np.ndarray | None = None,
              height: float | None = None, in_place: bool = False) -> tuple[Motion, dict]:
    """``output`` with its ankles held to the content's during the content's foot contacts, and
    what was done.

    Contacts are detected on the content with ``contacts.contact_mask`` at the content's skeleton height
    (``motion.skeleton_height``, as the evaluation does): a foot is in contact where its ankle or its
    toe (the ankle's child named "toe", if any) is. Per contact segment, the output's ankle follows the
    content's ankle, shifted by the mean of (output - content) over the segment: the output keeps its
    own foot placement, and its foot moves during the contact only as the content's did, so the sliding
    the transfer added goes and an output equal to the content is left as it is. Where that placement is
    out of the leg's reach from the hip on some frame of the segment (a planted leg is nearly straight),
    the segment's shift is shortened toward the content's placement until every goal is in reach
    (``contacts.reachable_share``): the foot lands nearer the content's spot rather than slide.
    ``blend`` seconds before and after, the ankle eases from its own path to that goal
    (``contacts.lock_weights``). Each knee turns about its hinge (``legik.knee_hinge``): that of
    ``typical (J, 4)``, a typical local rotation per joint (a model's training mean, say) when given,
    else of this clip's knee. Only the local rotations of each leg's hip, knee and ankle change, and
    only on those frames (``legik.two_bone_ik``); the ankle keeps its world orientation, except while
    the content's toe is planted: then the foot turns so that the toe follows the content's toe in the
    same way (``solve._hold_toes``). Returns a new Motion (the inputs are not changed) and an info dict:
    ``legs`` (per leg label: joint names, ``contact_frames``, ``segments``, ``changed_frames``,
    ``unreachable_frames`` where the goal was out of the leg's reach and the leg was stretched toward
    it, ``toe_frames`` where the foot was turned), ``skipped`` (side -> why), and ``reason`` when
    nothing was changed. ``legs`` (found by role, ``msxfer.rig``), the file's ``up (3,)`` axis and body
    ``height`` replace the search by joint name, +Y and the rest height. ``in_place``: the new rotations
    are written into ``output.rotations`` and ``output`` itself is returned (a 10-minute take is then
    not copied).
    """
    return lock_feet_many([LockJob(output, content, typical, legs, up, height)], blend, in_place)[0]


@dataclass
class LockJob:
    """One output to lock against its content: ``lock_feet``'s arguments but ``blend`` and ``in_place``."""

    output: Motion
    content: Motion
    typical: np.ndarray | None = None
    legs: list[Leg] | None = None
    up: np.ndarray | None = None
    height: float | None = None


def lock_feet_many(jobs: list[LockJob], blend: float = 0.1, in_place: bool = False,
                   catch: tuple[type[BaseException], ...] = ()) -> list:
    """``lock_feet`` of each job, in job order. Short clips with one hierarchy, legs, up axis, frame
    time and ``typical`` pose are locked in one pass of up to ``GROUP_CELLS`` joint-frames, one after
    another (a folder's takes: each numpy step once per group, not once per clip). Every step is per
    frame or per contact segment, and neither crosses from one clip to the next, so each output
    gets the bits of its own call. ``catch``: an error of these types fails its job alone, whose
    result is then the error (a pass of several clips writes nothing until it is done, so its clips
    are tried again one by one)."""
    results: list = [None] * len(jobs)
    together: dict[tuple, list[tuple[int, list[Leg], dict, list, float]]] = {}
    for k, job in enumerate(jobs):
        output, content = job.output, job.content
        if output.n_frames != content.n_frames or not output.skeleton.same_topology(content.skeleton):
            results[k] = (_result(output, None, in_place), {
                "legs": {}, "skipped": {}, "reason": "output and content differ in frame count or skeleton"})
            continue
        legs, skipped = find_legs(output) if job.legs is None else (list(job.legs), {})
        if not legs:
            results[k] = (_result(output, None, in_place), {
                "legs": {}, "skipped": skipped, "reason": "no leg found: " + "; ".join(skipped.values())})
            continue
        hinges = [knee_hinge(job.typical[leg.knee][None], min_bend=1e-3) if job.typical is not None else
                  knee_hinge(np.concatenate([content.rotations[:, leg.knee], output.rotations[:, leg.knee]]))
                  for leg in legs]
        scale = skeleton_height(content.skeleton) if job.height is None else job.height
        sk = output.skeleton
        alone = output.n_frames == 0 or (job.typical is None and any(h is None for h in hinges))
        key = ((k,) if alone else
               (sk.names, sk.parents.tobytes(), output.frame_time, tuple(legs), tuple(skipped.items()),
                None if job.up is None else np.asarray(job.up, dtype=float).tobytes(),
                None if job.typical is None else np.asarray(job.typical).tobytes()))
        together.setdefault(key, []).append((k, legs, skipped, hinges, scale))
    for members in together.values():
        for chunk in _chunks(members, [jobs[m[0]].output.n_frames for m in members],
                             jobs[members[0][0]].output.skeleton.n_joints):
            try:
                done = _lock_chunk([jobs[m[0]] for m in chunk], chunk, blend, in_place)
            except catch as e:
                done = [e] if len(chunk) == 1 else [_alone(jobs[m[0]], m, blend, in_place, catch) for m in chunk]
            for k, out in zip([m[0] for m in chunk], done):
                results[k] = out
    return results


def _alone(job: LockJob, member: tuple, blend: float, in_place: bool, catch: tuple):
    """One job's lock in a pass of its own, or the error it raised (of the types ``catch``)."""
    try:
        return _lock_chunk([job], [member], blend, in_place)[0]
    except catch as e:
        return e


GROUP_CELLS = 1 << 18  # joint-frames locked in one pass at most (8192 frames of a 32-joint skeleton): a
# folder's short takes together, a long one alone; its copies are bounded on skeletons of many joints too


def _chunks(members: list, lengths: list[int], joints: int):
    """``members`` in runs of at most ``GROUP_CELLS`` joint-frames in all (a longer clip alone)."""
    run, n = [], 0
    for m, t in zip(members, lengths):
        if run and (n + t) * joints > GROUP_CELLS:
            yield run
            run, n = [], 0
        run.append(m)
        n += t
    if run:
        yield run


def _lock_chunk(jobs: list[LockJob], members: list, blend: float, in_place: bool) -> list[tuple[Motion, dict]]:
    """The lock of some clips with one hierarchy, legs and up axis, one after another in one pass."""
    _, legs, skipped, _, _ = members[0]
    up = jobs[0].up
    if len(jobs) == 1:
        job, (_, _, _, hinges, scale) = jobs[0], members[0]
        rotations, infos = solve.lock_pass(job.output, job.content, legs, skipped, hinges, up, scale, blend,
                                           in_place, None)
        return [(_result(job.output, rotations, in_place), infos[0])]
    clips = Clips.of([job.output.n_frames for job in jobs])
    # each leg's hinge: one for all (from the typical pose) or each clip's own, frame by frame
    hinges = [h if jobs[0].typical is not None else np.repeat(np.stack([m[3][i] for m in members]), clips.lengths,
                                                              axis=0)
              for i, h in enumerate(members[0][3])]
    scale = np.repeat(np.array([m[4] for m in members], dtype=float), clips.lengths)
    sk, ft = jobs[0].output.skeleton, jobs[0].output.frame_time

    def joined(motions):
        return Motion(sk, np.concatenate([m.rotations for m in motions]),
                      np.concatenate([m.translations for m in motions]), ft)

    rotations, infos = solve.lock_pass(joined([j.output for j in jobs]), joined([j.content for j in jobs]), legs,
                                       skipped, hinges, up, scale, blend, True, clips)
    out = []
    for job, c0, c1, info in zip(jobs, clips.starts.tolist(), clips.ends.tolist(), infos):
        if in_place:
            job.output.rotations[...] = rotations[c0:c1]
            out.append((job.output, info))
        else:
            out.append((job.output.copy(rotations=rotations[c0:c1].copy()), info))
    return out


def _result(output: Motion, rotations: np.ndarray | None, in_place: bool) -> Motion:
    """What ``lock_feet`` returns: ``output`` itself when locking in place, else a new Motion."""
    if in_place:
        return output
    return output.copy() if rotations is None else output.copy(rotations=rotations)
