"""Foot lock: while the content's feet are planted, the output's feet move as the content's do
(two-bone leg IK), so a transfer adds almost no foot sliding.

``lock_feet(output, content)`` is a post-process for a transfer's output (which keeps the content's
frame count, root path and bone lengths but not its joint rotations, so planted feet slide);
``lock_feet_many`` does the same for many outputs, short clips of one skeleton in one pass. Also
here, the project's one definition of a foot contact, ``contact_mask`` (``evaluation.metrics``
measures sliding with it). Legs are found by joint name: an ankle (a name with "foot" or "ankle",
not "toe"), its parent the knee and grandparent the hip. Positions are in file units, +Y up.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from . import rotations as rot
from .legik import knee_hinge, leg_reach, solve_legs, turn_feet, two_bone_ik  # noqa: F401 (two_bone_ik: its home was here)
from .motion import Motion, Skeleton, chain_kinematics, chain_kinematics_many, skeleton_height

ANKLE_WORDS = ("foot", "ankle")
_TINY = 1e-9
SETTLED = 1e-4  # an ankle or toe this close to its goal (in skeleton heights) is left as it is
IK_BLOCK = 4096  # frames solved at a time (memory on long takes, not results)


def contact_mask(pos: np.ndarray, fps: float, scale, height: float = 0.05,
                 speed: float = 0.5, up: np.ndarray | None = None, clips: Clips | None = None) -> np.ndarray:
    """Contact frames ``(T, F)`` of foot joints with world positions ``pos (T, F, 3)``: lower than
    ``height`` x scale above that joint's lowest point in the clip, and slower than ``speed`` x scale
    per second. ``clips``: ``pos`` holds several clips one after another (each its own ground and
    first frame), and ``scale`` may be per frame ``(T,)``."""
    elevation = pos[..., 1] if up is None else pos @ up  # up (3,): the file's up axis, default +Y
    if clips is None:
        ground = elevation.min(axis=0)
    else:
        ground = np.repeat(np.minimum.reduceat(elevation, clips.starts, axis=0), clips.lengths, axis=0)
    v = rot.norm(np.diff(pos, axis=0, prepend=pos[:1])) * fps
    first = np.array([0]) if clips is None else clips.starts
    more = (first + 1) < (len(pos) if clips is None else clips.ends)  # clips of more than one frame
    v[first[more]] = v[first[more] + 1]
    v[first[~more]] = 0.0
    scale = np.asarray(scale, dtype=float)
    scale = scale[:, None] if scale.ndim else scale
    return (elevation - ground < height * scale) & (v < speed * scale)


@dataclass(frozen=True)
class Clips:
    """Clips laid one after another in one array of frames: where each starts and ends."""

    starts: np.ndarray  # (n,) first frame of each clip
    ends: np.ndarray  # (n,) one past its last

    @classmethod
    def of(cls, lengths) -> "Clips":
        ends = np.cumsum(np.asarray(lengths, dtype=np.int64))
        return cls(ends - np.asarray(lengths, dtype=np.int64), ends)

    @property
    def lengths(self) -> np.ndarray:
        return self.ends - self.starts

    def sums(self, mask: np.ndarray) -> np.ndarray:
        """Per clip, how many frames of ``mask (T,)`` are set."""
        c = np.concatenate([[0], np.cumsum(mask, dtype=np.int64)])
        return c[self.ends] - c[self.starts]

    def counts(self, frames: np.ndarray) -> np.ndarray:
        """Per clip, how many of the sorted frame indices ``frames`` fall in it."""
        return np.searchsorted(frames, self.ends) - np.searchsorted(frames, self.starts)


@dataclass(frozen=True)
class Leg:
    """Joint indices of one leg: hip (upper leg), knee, ankle and the ankle's toe child (or None)."""

    label: str
    hip: int
    knee: int
    ankle: int
    toe: int | None


def side_of(name: str) -> str:
    """The side a joint name says (``LeftFoot``, ``l_ankle``, ``lFoot``, ``Bip01_R_Foot``, ``foot.R``):
    "left", "right", else the name itself."""
    low = name.lower()
    for side in ("left", "right"):
        if side in low:
            return side
    sep = r"[_.:\-\s]"
    m = (re.match(rf"([lr])(?:{sep}|(?=[A-Z]))", low[:1] + name[1:])  # l_ankle, LFoot, lFoot
         or re.match(r"([lr])(?:foot|ankle|shin|thigh|leg|knee|toe|hip)", low)  # lfoot, rthigh
         or re.search(rf"{sep}([lr]){sep}", low)  # bip01_r_foot
         or re.search(rf"{sep}([lr])$", low))  # foot.r
    return {"l": "left", "r": "right"}[m.group(1)] if m else name


def find_legs(motion: Motion) -> tuple[list[Leg], dict[str, str]]:
    """The legs of ``motion``'s skeleton, and why each side that has none was skipped."""
    sk: Skeleton = motion.skeleton
    names = [n.lower() for n in sk.names]
    is_ankle = [any(w in n for w in ANKLE_WORDS) and "toe" not in n for n in names]
    legs, skipped = [], {}
    for a in range(sk.n_joints):
        if not is_ankle[a] or any(is_ankle[p] for p in _ancestors(sk.parents, a)):
            continue
        label = side_of(sk.names[a])
        if label in skipped or any(leg.label == label for leg in legs):
            label = sk.names[a]  # a second ankle on one side: known by its own name
        knee = int(sk.parents[a])
        hip = int(sk.parents[knee]) if knee >= 0 else -1
        if hip < 0 or sk.parents[hip] < 0:
            skipped[label] = f"{sk.names[a]}: chain too short (needs a hip that is not the root and a knee)"
        elif np.linalg.norm(motion.translations[:, [knee, a]], axis=-1).min(initial=np.inf) <= _TINY:
            skipped[label] = f"{sk.names[a]}: a leg bone of zero length"
        else:
            toes = [c for c in np.flatnonzero(sk.parents == a) if "toe" in names[c]]
            legs.append(Leg(label, hip, knee, a, int(toes[0]) if toes else None))
    for side in ("left", "right"):
        if side not in skipped and all(leg.label != side for leg in legs):
            skipped[side] = "no foot or ankle joint"
    return legs, skipped


def _ancestors(parents: np.ndarray, j: int):
    """The joints above ``j``, nearest first."""
    p = int(parents[j])
    while p >= 0:
        yield p
        p = int(parents[p])


def lock_weights(contact: np.ndarray, pos: np.ndarray, frame_time: float, blend: float,
                 reach: tuple[np.ndarray, np.ndarray] | None = None, clips: Clips | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """IK weight ``(T,)`` in [0, 1] and goal ``(T, 3)`` of a foot with contact frames ``contact (T,)``.

    Each contiguous contact segment's goal is the mean of ``pos (T, 3)`` over it, at weight 1;
    frames within ``blend`` seconds before and after it (and not in another segment) ramp from 0 to
    1 (smoothstep). Where ramps overlap the goals are averaged by weight. Weight 0 elsewhere.
    ``reach``: ``(d (T, 3), radius (T,))``: a segment's goal is shortened (``reachable_share``) so
    that ``d + goal`` stays within ``radius`` on each of its frames where ``d`` is. ``clips``: the
    frames hold several clips one after another; no segment or ramp crosses from one to the next.
    """
    contact = np.asarray(contact, dtype=bool)
    t = len(contact)
    total = np.zeros(t)
    goal_sum = np.zeros((t, 3))
    ramp = int(np.floor(blend / frame_time + 1e-9)) if blend > 0 else 0
    for s, e, c0, c1 in _segments(contact, clips):
        lo, hi = max(c0, s - ramp), min(c1, e + ramp)
        idx = np.arange(lo, hi)
        dist = np.maximum(np.maximum(s - idx, idx - (e - 1)), 0) * frame_time
        x = np.clip(1.0 - dist / blend, 0.0, 1.0) if blend > 0 else (dist == 0).astype(float)
        w = x * x * (3.0 - 2.0 * x)
        w[:s - lo][contact[lo:s]] = 0.0  # a ramp never reaches into another segment
        w[e - lo:][contact[e:hi]] = 0.0
        mean = pos[s:e].mean(axis=0)
        if reach is not None:
            share = reachable_share(reach[0][lo:hi][w > 0], mean, reach[1][lo:hi][w > 0])
            mean = mean if share >= 1.0 else share * mean
        total[lo:hi] += w
        goal_sum[lo:hi] += w[:, None] * mean
    goal = goal_sum / np.where(total > 0, total, 1.0)[:, None]
    return np.minimum(total, 1.0), goal


def _runs(contact: np.ndarray, clips: Clips) -> tuple[np.ndarray, np.ndarray]:
    """First frames and ends (one past the last) of the runs of contact frames ``(T,)``, a run cut
    where a clip ends."""
    t = len(contact)
    first, last = np.zeros(t, dtype=bool), np.zeros(t, dtype=bool)
    first[clips.starts[clips.starts < t]], last[clips.ends[clips.ends > 0] - 1] = True, True
    begin = np.flatnonzero(contact & (first | ~np.roll(contact, 1)))
    end = np.flatnonzero(contact & (last | ~np.roll(contact, -1))) + 1
    return begin, end


def _segments(contact: np.ndarray, clips: Clips | None):
    """``(start, end, clip start, clip end)`` of each run of contact frames ``(T,)`` (``_runs``)."""
    clips = Clips.of([len(contact)]) if clips is None else clips
    begin, end = _runs(contact, clips)
    clip = np.searchsorted(clips.starts, begin, side="right") - 1
    return zip(begin.tolist(), end.tolist(), clips.starts[clip].tolist(), clips.ends[clip].tolist())


def lock_feet(output: Motion, content: Motion, blend: float = 0.1, typical: np.ndarray | None = None,
              legs: list[Leg] | None = None, up: np.ndarray | None = None,
              height: float | None = None, in_place: bool = False) -> tuple[Motion, dict]:
    """``output`` with its ankles held to the content's during the content's foot contacts, and
    what was done.

    Contacts are detected on the content with ``contact_mask`` at the content's skeleton height
    (``motion.skeleton_height``, as the evaluation does): a foot is in contact where its ankle or its
    toe (the ankle's child named "toe", if any) is. Per contact segment, the output's ankle follows
    the content's ankle, shifted by the mean of (output - content) over the segment: the output keeps
    its own foot placement, and its foot moves during the contact only as the content's did, so the
    sliding the transfer added goes and an output equal to the content is left as it is. Where that
    placement is out of the leg's reach from the hip on some frame of the segment (a planted leg is
    nearly straight), the segment's shift is shortened toward the content's placement until every
    goal is in reach (``reachable_share``): the foot lands nearer the content's spot rather than
    slide. ``blend``
    seconds before and after, the ankle eases from its own path to that goal (``lock_weights``).
    Each knee turns about its hinge (``knee_hinge``): that of ``typical (J, 4)``, a typical local
    rotation per joint (a model's training mean, say) when given, else of this clip's knee. Only the
    local rotations of each leg's hip, knee and ankle change, and only on those frames
    (``legik.two_bone_ik``); the ankle keeps its world orientation, except while the content's toe is
    planted: then the foot turns so that the toe follows the content's toe in the same way
    (``_hold_toes``). Returns a new Motion (the inputs are not changed) and an info dict: ``legs``
    (per leg label: joint names, ``contact_frames``, ``segments``, ``changed_frames``,
    ``unreachable_frames`` where the goal was out of the leg's reach and the leg was stretched
    toward it, ``toe_frames`` where the foot was turned), ``skipped`` (side -> why), and
    ``reason`` when nothing was changed. ``legs`` (found by role, ``msxfer.rig``), the file's
    ``up (3,)`` axis and body ``height`` replace the search by joint name, +Y and the rest height.
    ``in_place``: the new rotations are written into ``output.rotations`` and ``output`` itself is
    returned (a 10-minute take is then not copied).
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
        rotations, infos = _lock(job.output, job.content, legs, skipped, hinges, up, scale, blend, in_place, None)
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

    rotations, infos = _lock(joined([j.output for j in jobs]), joined([j.content for j in jobs]), legs, skipped,
                             hinges, up, scale, blend, True, clips)
    out = []
    for job, c0, c1, info in zip(jobs, clips.starts.tolist(), clips.ends.tolist(), infos):
        if in_place:
            job.output.rotations[...] = rotations[c0:c1]
            out.append((job.output, info))
        else:
            out.append((job.output.copy(rotations=rotations[c0:c1].copy()), info))
    return out


def _lock(output: Motion, content: Motion, legs: list[Leg], skipped: dict, hinges: list, up, scale, blend: float,
          in_place: bool, clips: Clips | None) -> tuple[np.ndarray, list[dict]]:
    """``lock_feet``'s work on one clip, or on several one after another (``clips``; ``scale``, the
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
            target, f = _follow(contact, world_pos[:, leg.ankle], content_pos[:, leg.ankle], output.frame_time,
                                blend, scale, reach, clips)
            plans.append(_Plan(leg, hinge, target, f, contact, np.zeros(len(f), dtype=bool)))
        _solve(rotations, world_rot, world_pos, parents, plans)
        # a toe's chain is the tracks' but for its leg's IK frames, unless an earlier leg moved a joint of it
        toes = [(p, _leg_pose(world_rot, world_pos, posed, p.leg, p.frames)
                 if not changed.intersection([p.leg.toe, *_ancestors(parents, p.leg.toe)]) else None)
                for p in plans if p.leg.toe is not None]
        _hold_toes(toes, posed, content_pos, scale, blend, rotations, up, clips)
        changed |= {j for leg in group for j in (leg.hip, leg.knee, leg.ankle)}
        done += len(group)
        solved += plans
    return rotations, _infos(solved, skipped, names, clips or Clips.of([output.n_frames]))


def _infos(plans: list, skipped: dict, names, clips: Clips) -> list[dict]:
    """Each clip's info (``lock_feet``) from the plans of its pass."""
    counts = {}
    for p in plans:
        counts[p.leg.label] = (clips.sums(p.contact), clips.counts(_runs(p.contact, clips)[0]), clips.counts(p.frames),
                               clips.counts(p.frames[p.unreachable]),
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


def _result(output: Motion, rotations: np.ndarray | None, in_place: bool) -> Motion:
    """What ``lock_feet`` returns: ``output`` itself when locking in place, else a new Motion."""
    if in_place:
        return output
    return output.copy() if rotations is None else output.copy(rotations=rotations)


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
    chains = [{end, *_ancestors(parents, end)} for end in (leg.ankle if leg.toe is None else leg.toe for leg in legs)]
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
            for j, q in zip((p.leg.hip, p.leg.knee, p.leg.ankle), new):
                rotations[fb, j] = q[at]
            p.unreachable[run] = unreachable[at]


def _leg_pose(world_rot, world_pos, posed: Motion, leg: Leg, f: np.ndarray) -> tuple[np.ndarray, ...]:
    """World rotations of ``leg``'s knee and ankle and world positions of its ankle and toe ``(T, .)``
    in ``posed``, from tracks of the pose before its hip, knee and ankle changed on frames ``f``:
    those frames recomputed from the hip down with ``chain_kinematics``'s products (the same bits)."""
    r_knee, r_ankle = world_rot[:, leg.knee].copy(), world_rot[:, leg.ankle].copy()
    p_ankle, p_toe = world_pos[:, leg.ankle].copy(), world_pos[:, leg.toe].copy()
    parents = posed.skeleton.parents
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
            if j == leg.knee:
                r_knee[fb] = r
        r_ankle[fb], p_ankle[fb] = r, p
        p_toe[fb] = p + rot.rotate(r, t[:, leg.toe])
    return r_knee, r_ankle, p_ankle, p_toe


def reachable_share(d: np.ndarray, m: np.ndarray, radius: np.ndarray) -> float:
    """The largest ``x`` in [0, 1] with ``|d_t + x m| <= radius_t`` on every frame whose ``d_t (N, 3)``
    is itself within ``radius_t (N,)`` (frames out of reach whatever ``x`` is do not count)."""
    mm = float(m @ m)
    dd = np.sum(d * d, axis=-1)
    ok = dd <= radius * radius
    if mm == 0.0 or not ok.any():
        return 1.0
    dm = d[ok] @ m
    # |d + x m|^2 <= r^2 holds at x = 0 and up to the larger root of the quadratic
    root = (-dm + np.sqrt(np.maximum(dm * dm - mm * (dd[ok] - radius[ok] ** 2), 0.0))) / mm
    return float(min(1.0, max(0.0, root.min())))


def _follow(contact: np.ndarray, out: np.ndarray, content: np.ndarray, frame_time: float, blend: float,
            scale, reach: tuple[np.ndarray, np.ndarray] | None = None, clips: Clips | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Where a joint at ``out (T, 3)`` should be: during each contact segment, ``content (T, 3)``
    shifted by the segment's mean ``out - content``, eased in and out (``lock_weights``); elsewhere
    where it is. With ``reach`` (``(hip (T, 3), radius (T,))``), a segment's shift is shortened toward
    the content's own placement as far as its goals need to be within the leg's reach: a foot that
    cannot stay where the output put it without stretching the leg would slide. Returns the targets
    and the frames that need moving. A joint already within ``SETTLED`` heights of its target (an
    output equal to the content up to float error) is left as it is: near a straight knee, solving
    for such a step would bend the knee by its square root. ``clips`` and ``scale`` per frame: as
    ``contact_mask``'s."""
    limit = None if reach is None else (content - reach[0], reach[1])
    shift, offset = lock_weights(contact, out - content, frame_time, blend, limit, clips)
    target = out + shift[:, None] * (content + offset - out)
    moved = (shift > 0) & (rot.norm(target - out) > SETTLED * scale)
    return target, np.flatnonzero(moved)


def _hold_toes(toes: list[tuple[_Plan, tuple | None]], output: Motion, content_pos: np.ndarray, scale,
               blend: float, rotations: np.ndarray, up: np.ndarray | None = None, clips: Clips | None = None) -> None:
    """While the content's toe is planted, turn the output's foot (its ankle's world rotation, by
    the shortest arc about the ankle) so that its toe follows the content's toe as the ankle follows
    the content's ankle (``legik.turn_feet``, all legs' rows together); writes the ankles' new local
    rotations into ``rotations`` and each plan's ``toe_frames``. Without this the toe turns with
    the model's foot while the heel lifts. Per plan, ``output``'s knee and ankle world rotations and
    ankle and toe positions (``_leg_pose``), or None to compute them here."""
    pieces = []
    for plan, pose in toes:
        leg = plan.leg
        if pose is None:
            world_rot, world_pos = chain_kinematics(output, [leg.toe])
            pose = world_rot[:, leg.knee], world_rot[:, leg.ankle], world_pos[:, leg.ankle], world_pos[:, leg.toe]
        r_knee, r_ankle, pa, pt = pose
        contact = contact_mask(content_pos[:, [leg.toe]], output.fps, scale, up=up, clips=clips)[:, 0]
        target, f = _follow(contact, pt, content_pos[:, leg.toe], output.frame_time, blend, scale, clips=clips)
        plan.toe_frames = f
        if len(f):
            pieces.append(((leg.ankle, pa[f], pt[f], target[f], r_knee[f], r_ankle[f]), f))
    for batch in _batches(pieces):
        pa, pt, goal, r_knee, r_ankle = (np.concatenate([item[k][run] for item, _, run, _ in batch]) for k in range(1, 6))
        new = turn_feet(pa, pt, goal, r_knee, r_ankle, up)
        for item, fb, _, at in batch:
            rotations[fb, item[0]] = new[at]


def _moved_by(earlier: list[Leg], leg: Leg, parents: np.ndarray) -> bool:
    """Whether a joint of an earlier leg is an ancestor of ``leg``'s hip (its pose then changed)."""
    changed = {j for e in earlier for j in (e.hip, e.knee, e.ankle)}
    return any(p in changed for p in _ancestors(parents, leg.hip))
