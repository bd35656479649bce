"""The scene of a preview: every motion sampled at the preview times and projected to panel pixels.

``Scene`` checks the request (``PreviewError`` names the file or the option at fault), stands every
figure up (``rig.stand_up``), plans the preview times (``k / fps`` seconds, subsampled to the frame
budget), samples each motion at them (``features.sample_at``), puts the camera (``geometry``) and
fits one scale and one centre for all panels; a ``Track`` per motion holds its joint pixels, bones
and sides. ``Scene.grid_segments`` gives the ground grid of a frame. Drawing is ``drawing``'s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import rotations as rot
from ..features import sample_at
from ..motion import Motion, world_positions
from ..rig import stand_up
from .geometry import body_joints, follow_camera, joint_sides, view_matrix

SHEET_COLUMNS = 8  # preview frames per contact-sheet row when ``every`` is not given
MIN_SIZE, MAX_SIZE = 16, 4096


class PreviewError(ValueError):
    """A preview that cannot be made; the message names the file or the option at fault."""


@dataclass
class Track:
    """One motion sampled at the preview times: joint pixels per frame, bones, colours."""

    label: str
    pixels: np.ndarray  # (N, J, 2) in panel pixels
    bones: np.ndarray  # (B, 2) joint index pairs (parent, child)
    sides: np.ndarray  # (B,) +1 left, -1 right, 0 centre
    names: tuple[str, ...]


class Scene:
    """The motions of one preview sampled at its times and projected to panel pixels, one camera and
    one scale for every panel; the arguments are ``preview.render``'s, ``sheet`` for a contact sheet."""

    def __init__(self, motions, labels, *, fps, size, overlay, follow, joint_names, max_frames, every, sheet):
        motions = list(motions)
        if not motions:
            raise PreviewError("no motions to preview")
        for m in motions:
            if not isinstance(m, Motion):
                raise PreviewError(f"expected Motion objects, got {type(m).__name__}")
        if labels is None:
            labels = [Path(getattr(m.source, "path", "") or f"motion {i + 1}").stem for i, m in enumerate(motions)]
        labels = [str(x) for x in labels]
        if len(labels) != len(motions):
            raise PreviewError(f"{len(labels)} labels for {len(motions)} motions; give one label per motion")
        _check_number("fps", fps, 1e-3, 1000.0)
        _check_number("size", size, MIN_SIZE, MAX_SIZE, integer=True)
        _check_number("max_frames", max_frames, 1, 100_000, integer=True)
        if every is not None:
            _check_number("every", every, 1, 1_000_000, integer=True)
        for i, m in enumerate(motions):
            if m.n_frames == 0:
                raise PreviewError(f"{_motion_name(m, labels[i], i)}: has 0 frames, nothing to preview")
        motions = stand_up(motions)  # each figure +Y up, as tall as the first
        self.size = s = int(size)
        self.fps = float(fps)
        self.overlay = bool(overlay)
        self.joint_names = bool(joint_names)
        self.labels = labels
        self.source_frames = [m.n_frames for m in motions]
        self._plan_times(motions, max_frames, every, sheet)

        # world positions at the preview times, and each motion's followed trajectory
        world = []
        cams = []
        shown = []
        for m in motions:
            rots, trans = sample_at(m, self.times)
            body = body_joints(m.skeleton)
            shown.append(body)
            world.append(world_positions(Motion(m.skeleton, rots, trans, m.frame_time))[:, body])
            cams.append(follow_camera(m, self.times) if follow else None)
        self.ground = float(min(w[..., 1].min() for w in world))
        self._world_box = None
        if not follow:
            allxz = np.concatenate([w.reshape(-1, 3) for w in world])
            lo, hi = allxz.min(0), allxz.max(0)
            centre = np.array([(lo[0] + hi[0]) / 2, 0.0, (lo[2] + hi[2]) / 2])
            fixed = (np.broadcast_to(centre, (len(self.times), 3)).copy(), np.zeros(len(self.times)))
            cams = [fixed] * len(motions)
            self._world_box = (lo, hi)
        elif self.overlay:
            cams = [cams[0]] * len(motions)  # one camera: the first motion's (the content)
        self.cams = cams
        view = view_matrix()
        cam_pts = [self._to_camera(w, c) @ view.T for w, c in zip(world, cams)]
        # one scale and one centre for every panel: the 2-D box of all frames of all motions
        uv = np.concatenate([p[..., :2].reshape(-1, 2) for p in cam_pts])
        ground_pt = np.array([0.0, 0.0, 0.0]) @ view.T  # the ground under the camera centre
        uv = np.concatenate([uv, ground_pt[None, :2]])
        lo, hi = uv.min(0), uv.max(0)
        height = max(float(max(w[..., 1].max() for w in world)) - self.ground, 0.0)
        ext = max(float((hi - lo).max()), height, 1e-9)
        span = np.maximum(hi - lo, 1e-3 * ext)
        self.px = px = Layout(s)
        self.scale = min(px.fit_w / span[0], px.fit_h / span[1])
        self.centre_uv = (lo + hi) / 2
        self.view = view
        self.tracks = []
        for m, lab, p, body in zip(motions, labels, cam_pts, shown):
            sk = m.skeleton
            where = np.full(sk.n_joints, -1)
            where[body] = np.arange(len(body))  # skeleton joint -> column of the shown joints
            pairs = [(j, int(par)) for j, par in enumerate(sk.parents) if par >= 0 and where[par] >= 0]
            bones = np.array([(where[par], where[j]) for j, par in pairs], dtype=np.int64).reshape(-1, 2)
            sides = joint_sides(sk.names, sk.parents)
            self.tracks.append(Track(lab, self._pixels(p), bones, np.array([sides[j] for j, _ in pairs], int),
                                      tuple(sk.names[j] for j in body)))
        # ground grid: spacing a round number near a fifth of the figure's height
        self.grid_step = _nice(max(height, ext * 0.25) / 5.0)
        self.grid_radius = 0.42 * s / self.scale
        self.n_panels = 1 if self.overlay else len(motions)
        self.width, self.height = self.n_panels * s, s

    # ---------------------------------------------------------------- time

    def _plan_times(self, motions, max_frames, every, sheet):
        durations = [(m.n_frames - 1) * m.frame_time for m in motions]
        self.duration = max(durations)
        # frames k / fps, and one more at the end for a clip whose end falls between two of them
        n_preview = int(math.ceil(self.duration * self.fps - 1e-6)) + 1
        step = int(every) if every is not None else (max(1, math.ceil(n_preview / SHEET_COLUMNS)) if sheet else 1)
        kept = len(range(0, n_preview, step))
        notes = []
        self.subsampled = False
        max_frames = int(max_frames)
        if kept > max_frames:
            wanted = step
            step = max(step + 1, math.ceil(n_preview / max_frames))
            notes.append(f"{kept} frames ({n_preview} preview frames at {self.fps:g} fps, {self.duration:.2f} s"
                         f"{f', one in {wanted} kept' if wanted > 1 else ''}) exceed the budget of {max_frames}: "
                         f"one in {step} drawn")
            self.subsampled = True
        self.step = step
        idx = np.arange(0, n_preview, step)
        self.times = np.minimum(idx / self.fps, self.duration)
        self.frame_ms = int(round(1000.0 * step / self.fps))
        if len(set(round(d, 6) for d in durations)) > 1:
            notes.append("clips of different length: the shorter ones hold their last pose")
        self.note = "; ".join(notes)

    # ---------------------------------------------------------------- geometry

    def _to_camera(self, pts: np.ndarray, cam) -> np.ndarray:
        """World points ``(N, K, 3)`` into the camera frame of each time (ground at y = 0)."""
        centre, yaw = cam
        q = rot.yaw_quat(-yaw)[:, None]
        rel = pts - np.stack([centre[:, 0], np.full(len(centre), self.ground), centre[:, 2]], -1)[:, None]
        return rot.rotate(np.broadcast_to(q, rel.shape[:-1] + (4,)), rel)

    def _pixels(self, cam_pts_view: np.ndarray) -> np.ndarray:
        uv = cam_pts_view[..., :2]
        px = self.px
        x = px.cx + self.scale * (uv[..., 0] - self.centre_uv[0])
        y = px.cy + self.scale * (uv[..., 1] - self.centre_uv[1])
        return np.stack([x, y], -1)

    def grid_segments(self, panel: int, k: int) -> np.ndarray:
        """Ground-grid segments ``(L, 2, 2)`` in pixels for panel ``panel`` at frame ``k``."""
        centre, yaw = self.cams[panel if not self.overlay else 0]
        c = centre[k]
        d = self.grid_step
        if self._world_box is not None:
            lo, hi = self._world_box
            x0, x1 = lo[0] - d, hi[0] + d
            z0, z1 = lo[2] - d, hi[2] + d
            xs = np.arange(math.ceil(x0 / d), math.floor(x1 / d) + 1) * d
            zs = np.arange(math.ceil(z0 / d), math.floor(z1 / d) + 1) * d
            segs = [((x, z0), (x, z1)) for x in xs] + [((x0, z), (x1, z)) for z in zs]
        else:
            r = self.grid_radius
            segs = []
            for axis in (0, 2):
                cc = c[axis]
                for a in np.arange(math.ceil((cc - r) / d), math.floor((cc + r) / d) + 1) * d:
                    h = math.sqrt(max(r * r - (a - cc) ** 2, 0.0))
                    other = c[2 - axis]
                    if axis == 0:
                        segs.append(((a, other - h), (a, other + h)))
                    else:
                        segs.append(((other - h, a), (other + h, a)))
        if not segs:
            return np.zeros((0, 2, 2))
        xz = np.asarray(segs, dtype=float)  # (L, 2, 2) x, z
        pts = np.stack([xz[..., 0], np.full(xz.shape[:2], self.ground), xz[..., 1]], -1).reshape(1, -1, 3)
        cam = self._to_camera(pts, (centre[k:k + 1], yaw[k:k + 1])) @ self.view.T
        return self._pixels(cam)[0].reshape(-1, 2, 2)


@dataclass
class Layout:
    """Pixel layout of one square panel: title band on top, time band at the bottom."""

    s: int

    def __post_init__(self):
        s = self.s
        self.title_px = min(max(s * 0.045, 6.0), 16.0)
        self.time_px = self.title_px * 0.8
        self.top = self.title_px * 1.9
        self.bottom = self.time_px * 1.8
        pad = max(2.0, s * 0.04)
        self.fit_w = s - 2 * pad
        self.fit_h = max(s - self.top - self.bottom - pad, 1.0)
        self.cx = s / 2.0
        self.cy = self.bottom + pad / 2 + self.fit_h / 2


def _check_number(name, value, lo, hi, integer=False):
    try:
        ok = (float(value) == int(value)) if integer else math.isfinite(float(value))
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or not lo <= float(value) <= hi:
        kind = "an integer" if integer else "a number"
        raise PreviewError(f"{name} must be {kind} from {lo:g} to {hi:g}, got {value!r}")


def _motion_name(m: Motion, label: str | None, i: int) -> str:
    path = getattr(m.source, "path", "") or ""
    return path or (label if label else f"motion {i + 1}")


def _nice(x: float) -> float:
    """The smallest of 1, 2, 5 times a power of ten that is at least ``x`` (x > 0)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    p = 10.0 ** math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * p >= x * (1 - 1e-9):
            return m * p
    return 10.0 * p
