"""Plausibility of a styled output against its content, on the file's own skeleton and axes.

Figures (all per clip): ``tilt_median``/``tilt_max`` degrees between the content's and the
output's torso (hips to head), ``lean_max`` the most the output's torso leans further from the up
axis than the content's does on the same frame (degrees: a torso that straightens up leans less,
one that tips over leans more), ``leg_max`` the same for each leg (hip to ankle) against straight
down (a leg that lifts further than the content's), ``move_max``/``move_median`` the largest joint displacement per
frame in body heights, ``sink`` how far the output's lowest joint goes below the content's lowest
point (body heights), ``change`` the mean joint displacement (body heights).

``LIMITS`` are the bounds an output must stay within to be written (``problems``): a style bends
the torso and moves the limbs, but it does not tip the body over or push it into the floor.
- ``lean_max`` < 65 degrees: the real Xia clips lean at most 76 degrees from upright (an old
  walk; the median old clip 42, the other styles 7-32), so a walk bent 65 degrees further than
  its content is bent double. On the validation split the shipped checkpoint goes past it in 0 of
  376 transfers at strength 1, 2 at 1.5 and 30 at 2.
- ``leg_max`` < 60 degrees: a style changes the stride, not a walk into a kick or a sit in the
  air. The shipped checkpoint lifts a leg at most 41 degrees further than the content on the
  validation split at strength 1 (1 of 376 past 40), 69 at 1.5 (1 past 60); a DAZ walk given
  to the unseen-style checkpoint came out with both legs held out in front (82 degrees).
- ``sink`` < 0.07 body heights (12 cm on a 1.7 m body): legs straightened under hips held at the
  content's height put the feet through the floor. The shipped checkpoint: 1 of 376 at strength 1,
  3 at 1.5.
Not bounded: ``tilt`` and ``move``, which measure how far the output is from its content, not
whether it is a body: an old, bent walk given a strutting clip stands up (tilt 86 degrees), and a
run given a childlike clip throws its arms out (a hand 0.75 body heights from the content's).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..motion import Motion, chain_kinematics_many, skeleton_height
from .axes import Axes
from .roles import Roles

LIMITS = dict(lean_max=65.0, leg_max=60.0, sink=0.07)  # degrees, degrees, body heights
_WHAT = dict(lean_max="the torso leans {v:.1f} degrees further from upright than the content's (at most {lim:g})",
             leg_max="a leg lifts {v:.1f} degrees further from straight down than the content's (at most {lim:g})",
             sink="a joint sinks {v:.3f} body heights below the content's floor (at most {lim:g})")


BLOCK = 1024  # content frames measured in one pass: short clips together, a long take in pieces (measured: a
# pass of 1024 frames costs 0.8x one clip at a time, one of 4096 1.4x, its arrays no longer in cache)
CHECK_FPS = 60.0  # frames per second measured, at least: a 120 fps take is read every second frame. The
# model's change is smoothed over 33 ms and the foot lock eases over 0.1 s, so the figures hardly move:
# on the validation split at strengths 1 / 1.5 / 2 (384 transfers each) no refusal changes and no
# figure by more than 1.4 degrees or 0.004 body heights; it halves the check's cost
_NAMES = ("tilt_median", "tilt_max", "lean_max", "leg_max", "move_median", "move_max", "sink", "change")


def plausibility(content: Motion, output: Motion, roles: Roles | None, axes: Axes | None) -> dict[str, float]:
    """The figures above for ``output`` against ``content`` (same skeleton and frames), on at least
    ``CHECK_FPS`` frames per second, measured ``BLOCK`` frames at a time (the same figures). A
    skeleton with no roles (``roles`` and ``axes`` None) has no torso to tilt (0) and is taken as +Y
    up, at its rest height (``motion.skeleton_height``)."""
    return plausibility_many([(content, output)], roles, axes)[0]


def plausibility_many(pairs: list[tuple[Motion, Motion]], roles: Roles | None, axes: Axes | None,
                      heights: list[float | None] | None = None) -> list[dict[str, float]]:
    """``plausibility`` of each ``(content, output)`` pair, all on one hierarchy with the same
    ``roles`` and ``axes`` (a folder of one rig's takes): the short clips' frames side by side in
    one forward-kinematics pass of up to ``BLOCK`` content frames (fewer numpy calls per frame; see
    ``BLOCK``), each figure that clip's own (every per-frame product is its row's alone; only
    ``change``'s sum may differ in its last bits). Each pair's body height is ``heights[k]`` where
    given (each file's own, when one rig's files differ in size), else ``axes.height``, or its rest
    height without roles."""
    if not pairs:
        return []
    pairs = [(_every(c, _step(c)), _every(o, _step(c))) for c, o in pairs]
    up = np.array([0.0, 1.0, 0.0]) if axes is None else np.asarray(axes.up, dtype=float)
    frames: list[dict[str, list[np.ndarray]]] = [{k: [] for k in ("tilt", "lean", "leg", "move", "low_c", "low_o",
                                                                  "moved")} for _ in pairs]
    for batch in _batches([c.n_frames for c, _ in pairs]):
        joined = [_joined([(pairs[i][side], a, b) for i, a, b in batch]) for side in (0, 1)]
        (_, wc), (_, wo) = chain_kinematics_many(joined, range(joined[0].skeleton.n_joints), [False, False])
        pc, po = wc.data, wo.data  # every joint, in order; the batch's frames one clip after another
        tilt, lean = (np.zeros(len(pc)), np.zeros(len(pc))) if roles is None else _tilt(pc, po, roles, up)
        leg = np.zeros(len(pc)) if roles is None else np.max([
            _from(po[:, f] - po[:, h], -up) - _from(pc[:, f] - pc[:, h], -up)
            for h, f in ((roles.joints[f"{s}_upper_leg"], roles.joints[f"{s}_foot"]) for s in ("left", "right"))], axis=0)
        move = np.linalg.norm(po - pc, axis=-1)  # (frames, J), file units
        low_c, low_o = (pc @ up).min(axis=1, initial=np.inf), (po @ up).min(axis=1, initial=np.inf)
        per = dict(tilt=tilt, lean=lean, leg=leg, move=move.max(axis=1, initial=0.0), low_c=low_c, low_o=low_o,
                   moved=move.sum(axis=1))
        at = 0
        for i, a, b in batch:
            for k, v in per.items():
                frames[i][k].append(v[at:at + b - a])
            at += b - a
    heights = [None] * len(pairs) if heights is None else heights
    return [_figures(f, c, axes if h is None else h) for f, (c, _), h in zip(frames, pairs, heights)]


def _step(m: Motion) -> int:
    """Every how many frames ``m`` is measured: at least ``CHECK_FPS`` per second."""
    return max(1, int(m.fps // CHECK_FPS + 1e-9))


def _every(m: Motion, k: int) -> Motion:
    return m if k == 1 else replace(m, rotations=m.rotations[::k], translations=m.translations[::k])


def _batches(lengths: list[int]):
    """Pieces ``(clip, first frame, end frame)`` of clips of ``lengths`` frames, at most ``BLOCK``
    frames each, in batches of at most ``BLOCK`` frames (consecutive clips; a clip with no frames in none)."""
    batch, n = [], 0
    for i, t in enumerate(lengths):
        for a in range(0, t, BLOCK):
            b = min(t, a + BLOCK)
            if batch and n + b - a > BLOCK:
                yield batch
                batch, n = [], 0
            batch.append((i, a, b))
            n += b - a
    if batch:
        yield batch


def _joined(pieces: list[tuple[Motion, int, int]]) -> Motion:
    """The frames ``[a, b)`` of each motion (one hierarchy), one after another (a single piece: views,
    as ``Motion.copy`` would first copy the whole take)."""
    m = pieces[0][0]
    if len(pieces) == 1:
        _, a, b = pieces[0]
        return replace(m, rotations=m.rotations[a:b], translations=m.translations[a:b])
    return replace(m, rotations=np.concatenate([p.rotations[a:b] for p, a, b in pieces]),
                   translations=np.concatenate([p.translations[a:b] for p, a, b in pieces]))


def _figures(per: dict[str, list[np.ndarray]], content: Motion, size: Axes | float | None) -> dict[str, float]:
    """One clip's figures from its per-frame measures (``plausibility_many``), in body heights of
    ``size`` (a height, the axes', or None: the rest height)."""
    if content.n_frames == 0:
        return dict.fromkeys(_NAMES, 0.0)
    height = skeleton_height(content.skeleton) if size is None else getattr(size, "height", size)
    tilt, lean, leg, move, low_c, low_o, moved = (np.concatenate(per[k]) for k in
                                                  ("tilt", "lean", "leg", "move", "low_c", "low_o", "moved"))
    move = move / height
    return dict(tilt_median=float(np.median(tilt)), tilt_max=float(tilt.max()), lean_max=float(lean.max()),
                leg_max=float(leg.max()), move_median=float(np.median(move)), move_max=float(move.max()),
                sink=float(max(0.0, low_c.min() - low_o.min()) / height),
                change=float(moved.sum() / height / max(1, content.n_frames * content.skeleton.n_joints)))


def _tilt(pc: np.ndarray, po: np.ndarray, roles: Roles, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(T,)`` degrees between the content's and the output's hips-to-head (to the top of the
    torso, ``Roles.top``, on a skeleton without a head joint), and ``(T,)`` how much further than
    the content's the output's leans from ``up``; from world positions ``(T, J, 3)``."""
    hips, head = roles.joints["hips"], roles.top()
    tc, to = pc[:, head] - pc[:, hips], po[:, head] - po[:, hips]
    tilt = _degrees(np.sum(tc * to, axis=-1) / np.maximum(np.linalg.norm(tc, axis=-1) * np.linalg.norm(to, axis=-1), 1e-12))
    return tilt, _from(to, up) - _from(tc, up)


def _from(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``(T,)`` degrees between vectors ``v (T, 3)`` and the unit ``axis (3,)``."""
    return _degrees(v @ axis / np.maximum(np.linalg.norm(v, axis=-1), 1e-12))


def _degrees(cos: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def problems(figures: dict[str, float], limits: dict[str, float] | None = None) -> list[str]:
    """What in ``figures`` (``plausibility``) passes ``limits`` (default ``LIMITS``; a subset of its
    keys), in words; empty when the output is plausible. A figure that is not a number (NaN) fails."""
    limits = LIMITS if limits is None else limits
    return [_WHAT[k].format(v=figures[k], lim=lim) for k, lim in limits.items() if not figures[k] < lim]
