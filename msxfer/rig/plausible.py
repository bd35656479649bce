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


BLOCK = 4096  # frames measured at a time: a 10-minute take needs no full-length position arrays


def plausibility(content: Motion, output: Motion, roles: Roles | None, axes: Axes | None) -> dict[str, float]:
    """The figures above for ``output`` against ``content`` (same skeleton and frames), measured
    ``BLOCK`` frames at a time (the same figures). A skeleton with no roles (``roles`` and ``axes``
    None) has no torso to tilt (0) and is taken as +Y up, at its rest height
    (``motion.skeleton_height``)."""
    if content.n_frames == 0:
        return dict.fromkeys(("tilt_median", "tilt_max", "lean_max", "leg_max", "move_median", "move_max", "sink",
                              "change"), 0.0)
    up, height = (np.array([0.0, 1.0, 0.0]), skeleton_height(content.skeleton)) if axes is None else (axes.up, axes.height)
    per_frame: dict[str, list[np.ndarray]] = {k: [] for k in ("tilt", "lean", "leg", "move")}
    low_c, low_o, moved = np.inf, np.inf, 0.0
    for a in range(0, content.n_frames, BLOCK):
        frames = slice(a, a + BLOCK)
        (_, wc), (_, wo) = chain_kinematics_many([_frames(content, frames), _frames(output, frames)],
                                                 range(content.skeleton.n_joints), [False, False])
        pc, po = wc.data, wo.data  # every joint, in order
        tilt, lean = (np.zeros(1), np.zeros(1)) if roles is None else _tilt(pc, po, roles, up)
        leg = np.zeros(1) if roles is None else np.max([
            _from(po[:, f] - po[:, h], -up) - _from(pc[:, f] - pc[:, h], -up)
            for h, f in ((roles.joints[f"{s}_upper_leg"], roles.joints[f"{s}_foot"]) for s in ("left", "right"))], axis=0)
        move = np.linalg.norm(po - pc, axis=-1) / height  # (frames, J)
        for k, v in (("tilt", tilt), ("lean", lean), ("leg", leg), ("move", move.max(axis=1, initial=0.0))):
            per_frame[k].append(v)
        low_c, low_o, moved = min(low_c, (pc @ up).min(initial=np.inf)), min(low_o, (po @ up).min(initial=np.inf)), moved + move.sum()
    tilt, lean, leg, move = (np.concatenate(per_frame[k]) for k in ("tilt", "lean", "leg", "move"))
    return dict(tilt_median=float(np.median(tilt)), tilt_max=float(tilt.max()), lean_max=float(lean.max()),
                leg_max=float(leg.max()), move_median=float(np.median(move)), move_max=float(move.max()),
                sink=float(max(0.0, low_c - low_o) / height),
                change=float(moved / max(1, content.n_frames * content.skeleton.n_joints)))


def _frames(m: Motion, frames: slice) -> Motion:
    """Some frames of ``m``, as views (``Motion.copy`` would first copy the whole take)."""
    return replace(m, rotations=m.rotations[frames], translations=m.translations[frames])


def _tilt(pc: np.ndarray, po: np.ndarray, roles: Roles, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(T,)`` degrees between the content's and the output's hips-to-head, and ``(T,)`` how much
    further than the content's the output's leans from ``up``; from world positions ``(T, J, 3)``."""
    hips, head = roles.joints["hips"], roles.joints["head"]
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
