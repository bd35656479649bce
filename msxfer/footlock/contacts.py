"""Foot contacts and the goals of the foot lock: where a foot is planted, and where it should be.

``contact_mask`` is the project's one definition of a foot contact (``evaluation.metrics`` measures
sliding with it). ``lock_weights`` turns contact frames into an IK weight and goal per frame (a
segment's mean, eased in and out), ``reachable_share`` shortens a goal's shift to what a leg can
reach, and ``follow`` gives a joint's targets from the content's path. ``Clips`` lays several clips
one after another in one array of frames: no contact segment or ramp crosses from one to the next.
Positions are in file units, +Y up unless an ``up`` axis is given.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import rotations as rot

SETTLED = 1e-4  # an ankle or toe this close to its goal (in skeleton heights) is left as it is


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


def contact_runs(contact: np.ndarray, clips: Clips) -> tuple[np.ndarray, np.ndarray]:
    """First frames and ends (one past the last) of the runs of contact frames ``(T,)``, a run cut
    where a clip ends."""
    t = len(contact)
    first, last = np.zeros(t, dtype=bool), np.zeros(t, dtype=bool)
    first[clips.starts[clips.starts < t]], last[clips.ends[clips.ends > 0] - 1] = True, True
    begin = np.flatnonzero(contact & (first | ~np.roll(contact, 1)))
    end = np.flatnonzero(contact & (last | ~np.roll(contact, -1))) + 1
    return begin, end


def _segments(contact: np.ndarray, clips: Clips | None):
    """``(start, end, clip start, clip end)`` of each run of contact frames ``(T,)`` (``contact_runs``)."""
    clips = Clips.of([len(contact)]) if clips is None else clips
    begin, end = contact_runs(contact, clips)
    clip = np.searchsorted(clips.starts, begin, side="right") - 1
    return zip(begin.tolist(), end.tolist(), clips.starts[clip].tolist(), clips.ends[clip].tolist())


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


def follow(contact: np.ndarray, out: np.ndarray, content: np.ndarray, frame_time: float, blend: float,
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
