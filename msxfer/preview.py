"""Stick-figure previews of motions: side-by-side or overlaid, as GIF, MP4 or a PNG contact sheet.

``render([content, output, style], ["content", "output", "style"], Path("compare.gif"))`` draws one
panel per motion (or one panel with all of them overlaid in different colours), every panel with
the same camera and scale, so that a difference in size, speed or posture between panels is a
difference between the motions.

What is drawn, per panel: the bones (each joint joined to its parent; left limbs blue, right limbs
red, the rest dark grey; a joint's side comes from its name -- ``Left``/``L``/``l`` versus
``Right``/``R``/``r`` as a word of the name, or as a prefix before a body-part word like ``lShldr``
or ``rhip`` -- or else from its nearest ancestor that has one), a ground grid at the height of the
lowest joint over all frames and all motions (the feet, for a standing figure), a title, the time
in seconds, and optionally every joint's name.

The projection is done here, not by mplot3d: a fixed oblique orthographic view (the camera turned
``AZIMUTH`` degrees about +Y and raised ``ELEVATION`` degrees) maps world points to the panel's
pixels, and matplotlib (Agg) draws 2-D lines. The camera either follows the character (``follow``:
it moves with the trajectory joint, ``features.trajectory_joint``, and turns with its heading, both
smoothed over ``SMOOTH_S`` seconds so that the gait's sway does not shake the picture; the grid
scrolls underneath) or stays fixed in the world, framing the whole clip. One scale fits the bounding
box of all frames of all motions (in the camera's frame) into the panel.

Time: every motion is sampled at the same instants ``k / fps`` seconds (slerp / lerp between its own
frames, ``features.sample_at``), so files of different frame rates play in sync; a motion shorter
than the longest holds its last pose. More frames than ``max_frames`` are subsampled (every n-th
preview frame, the playback rate lowered to match so the clip still plays in real time) and the
returned info says so. Motions are Y-up as everywhere in msxfer: a Z-up file is drawn lying down.

Output (``render``): by the file extension of ``out``, written atomically (a temporary file in the
output folder, then ``os.replace``):

- ``.gif``: the animation (Pillow; one palette for all frames, looping);
- ``.mp4``: the animation, H.264, only when the ``imageio-ffmpeg`` package is installed;
- ``.png``: a contact sheet: every ``every``-th preview frame (default: about 8 per row) in a strip,
  one row per motion (one row for ``overlay``), like Fig. 3 of the paper.

``frames`` returns the rendered frames as an array for other uses (and the tests).
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from . import rotations as rot
from .features import sample_at, trajectory_joint
from .motion import Motion, world_positions
from .rig import stand_up
from .fileio import atomic_path

FORMATS = (".gif", ".mp4", ".png")
AZIMUTH = 35.0  # degrees the camera is turned about +Y from straight in front of the character
ELEVATION = 18.0  # degrees the camera looks down
SMOOTH_S = 0.4  # seconds of smoothing of the followed trajectory (position and heading)
SHEET_COLUMNS = 8  # preview frames per contact-sheet row when ``every`` is not given
MIN_SIZE, MAX_SIZE = 16, 4096
_DPI = 128  # a power of two: size / dpi is exact, so the canvas is exactly size x size pixels

LEFT_COLOUR = "#1f5fbf"
RIGHT_COLOUR = "#d0342c"
CENTRE_COLOUR = "#333333"
GRID_COLOUR = "#c8c8c8"
BACKGROUND = "#ffffff"
OVERLAY_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")

_BODY_WORDS = ("hip", "knee", "ankle", "foot", "toe", "thigh", "shin", "leg", "upleg", "buttock", "collar",
               "clavicle", "shoulder", "shldr", "arm", "uparm", "forearm", "elbow", "wrist", "hand", "thumb",
               "finger", "index", "middle", "ring", "pinky", "heel", "knuckle")
_CAMEL = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|[0-9]+")


class PreviewError(ValueError):
    """A preview that cannot be made; the message names the file or the option at fault."""


# ---------------------------------------------------------------------------------------- API


def render(motions: Sequence[Motion], labels: Sequence[str] | None, out: str | os.PathLike, *, fps: float = 15,
           size: int = 320, overlay: bool = False, follow: bool = True, joint_names: bool = False,
           max_frames: int = 300, every: int | None = None) -> dict:
    """Write a preview of ``motions`` to ``out`` (.gif, .mp4 or .png contact sheet); returns info.

    ``labels``: one title per motion (None: the file names). ``size``: pixels of one square panel
    (a GIF/MP4 frame is ``len(motions) * size`` wide, ``size`` high; one panel with ``overlay``).
    ``every``: keep every ``every``-th preview frame (for a sheet, the default gives about
    ``SHEET_COLUMNS`` per row). Info: ``output``, ``format``, ``frames`` (rendered time steps),
    ``source_frames`` (per motion), ``subsampled``, ``note``, ``size`` ``[width, height]`` in
    pixels, ``frame_ms`` (GIF/MP4 display time of a frame), ``duration_s``, ``panels``.
    """
    out = Path(out)
    fmt = _check_output(out)
    scene = _Scene(motions, labels, fps=fps, size=size, overlay=overlay, follow=follow, joint_names=joint_names,
                   max_frames=max_frames, every=every, sheet=fmt == ".png")
    frame_ms = scene.frame_ms
    note = scene.note
    if fmt == ".gif":
        frame_ms = _write_gif(out, scene)
        if scene.fps / scene.step > 50:
            note = "; ".join(x for x in (note, "a GIF plays at most 50 frames per second: lower --fps") if x)
        width, height = scene.width, scene.height
    elif fmt == ".mp4":
        width, height = _write_mp4(out, scene)
    else:
        sheet = _sheet(scene)
        height, width = sheet.shape[:2]
        _atomic_save(out, lambda tmp: _save_png(sheet, tmp))
    return dict(output=str(out), format=fmt[1:], frames=len(scene.times), source_frames=scene.source_frames,
                subsampled=scene.subsampled, note=note, size=[int(width), int(height)],
                frame_ms=frame_ms, duration_s=round(scene.duration, 6), panels=scene.n_panels)


def frames(motions: Sequence[Motion], labels: Sequence[str] | None = None, *, fps: float = 15, size: int = 320,
           overlay: bool = False, follow: bool = True, joint_names: bool = False, max_frames: int = 300,
           every: int | None = None) -> np.ndarray:
    """The animation frames ``(N, size, P * size, 3)`` uint8 (P panels: the motions, or 1 overlaid)."""
    scene = _Scene(motions, labels, fps=fps, size=size, overlay=overlay, follow=follow, joint_names=joint_names,
                   max_frames=max_frames, every=every, sheet=False)
    return np.stack(list(scene.iter_frames()))


def render_files(paths: Sequence[str | os.PathLike], out: str | os.PathLike, labels: Sequence[str] | None = None,
                 **options) -> dict:
    """``render`` of BVH files (``BvhError`` for an unreadable one); labels default to the file names."""
    from .bvh import read_bvh

    if labels is not None and len(labels) != len(paths):
        raise PreviewError(f"{len(labels)} labels for {len(paths)} files; give one label per file")
    _check_output(Path(out))  # before reading anything
    motions = [read_bvh(p) for p in paths]
    labels = list(labels) if labels is not None else [Path(p).stem for p in paths]
    return render(motions, labels, out, **options)


def limb_side(name: str) -> int:
    """+1 for a left-side joint name, -1 for a right-side one, 0 when the name says neither."""
    words = []
    for part in re.split(r"[^A-Za-z0-9]+", name):
        words += _CAMEL.findall(part)
    side = 0
    for w in words:
        low = w.lower()
        s = 0
        if low in ("left", "l"):
            s = 1
        elif low in ("right", "r"):
            s = -1
        elif len(low) > 1 and low[0] in "lr" and low[1:].rstrip("0123456789") in _BODY_WORDS:
            s = 1 if low[0] == "l" else -1  # lhip, rthumb, lelbow (lowercase run-together names)
        if s:
            if side and s != side:
                return 0
            side = s
    return side


# ---------------------------------------------------------------------------------------- checks


def _check_output(out: Path) -> str:
    fmt = out.suffix.lower()
    if fmt not in FORMATS:
        raise PreviewError(f"{out}: unknown output type {out.suffix or '(no extension)'!r}; "
                           f"use one of {', '.join(FORMATS)}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise PreviewError(f"{out}: the output folder {parent} does not exist")
    if out.is_dir():
        raise PreviewError(f"{out}: is a folder, not a file name")
    if fmt == ".mp4":
        _mp4_module()  # fail before reading or rendering anything
    return fmt


def _motion_name(m: Motion, label: str | None, i: int) -> str:
    path = getattr(m.source, "path", "") or ""
    return path or (label if label else f"motion {i + 1}")


def _mp4_module():
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise PreviewError("MP4 output needs the imageio-ffmpeg package (pip install imageio-ffmpeg), "
                           "which ships its own ffmpeg; or write a .gif") from None
    return imageio_ffmpeg


# ---------------------------------------------------------------------------------------- scene


@dataclass
class _Track:
    """One motion sampled at the preview times: joint pixels per frame, bones, colours."""

    label: str
    pixels: np.ndarray  # (N, J, 2) in panel pixels
    bones: np.ndarray  # (B, 2) joint index pairs (parent, child)
    sides: np.ndarray  # (B,) +1 left, -1 right, 0 centre
    names: tuple[str, ...]


class _Scene:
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
            body = _body_joints(m.skeleton)
            shown.append(body)
            world.append(world_positions(Motion(m.skeleton, rots, trans, m.frame_time))[:, body])
            cams.append(_follow_camera(m, self.times) if follow else None)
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
        view = _view_matrix()
        cam_pts = [self._to_camera(w, c) @ view.T for w, c in zip(world, cams)]
        # one scale and one centre for every panel: the 2-D box of all frames of all motions
        uv = np.concatenate([p[..., :2].reshape(-1, 2) for p in cam_pts])
        ground_pt = np.array([0.0, 0.0, 0.0]) @ view.T  # the ground under the camera centre
        uv = np.concatenate([uv, ground_pt[None, :2]])
        lo, hi = uv.min(0), uv.max(0)
        height = max(float(max(w[..., 1].max() for w in world)) - self.ground, 0.0)
        ext = max(float((hi - lo).max()), height, 1e-9)
        span = np.maximum(hi - lo, 1e-3 * ext)
        self.px = px = _Layout(s)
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
            sides = _joint_sides(sk.names, sk.parents)
            self.tracks.append(_Track(lab, self._pixels(p), bones, np.array([sides[j] for j, _ in pairs], int),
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

    # ---------------------------------------------------------------- drawing

    def iter_frames(self) -> Iterator[np.ndarray]:
        """Frames ``(size, P * size, 3)`` uint8, one per preview time."""
        panels = [_Panel(self, [i] if not self.overlay else list(range(len(self.tracks))), i)
                  for i in range(self.n_panels)]
        try:
            for k, t in enumerate(self.times):
                yield np.concatenate([p.draw(k, t) for p in panels], axis=1)
        finally:
            for p in panels:
                p.close()


@dataclass
class _Layout:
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


class _Panel:
    """One matplotlib Agg canvas of ``size x size`` pixels, its artists updated frame by frame."""

    def __init__(self, scene: _Scene, tracks: list[int], panel: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D

        self.scene, self.panel, self.track_ids = scene, panel, tracks
        s = scene.size
        lay = scene.px
        pt = 72.0 / _DPI  # points per pixel
        self.fig = Figure(figsize=(s / _DPI, s / _DPI), dpi=_DPI, facecolor=BACKGROUND)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_axes((0, 0, 1, 1))
        ax.set_xlim(0, s)
        ax.set_ylim(0, s)
        ax.set_axis_off()
        ax.set_facecolor(BACKGROUND)
        self.grid = LineCollection([], colors=GRID_COLOUR, linewidths=max(0.6, s / 400) * pt, zorder=1,
                                   antialiaseds=True)
        ax.add_collection(self.grid)
        bone_lw = max(1.2, s / 130.0) * pt
        self.bones = []
        self.name_texts = []
        handles = []
        for n, ti in enumerate(tracks):
            tr = scene.tracks[ti]
            if scene.overlay:
                base = OVERLAY_COLOURS[n % len(OVERLAY_COLOURS)]
                cols = [_shade(base, 0.6) if sd > 0 else _shade(base, 1.45) if sd < 0 else base for sd in tr.sides]
                handles.append(Line2D([], [], color=base, lw=bone_lw * 1.5, label=tr.label))
            else:
                cols = [LEFT_COLOUR if sd > 0 else RIGHT_COLOUR if sd < 0 else CENTRE_COLOUR for sd in tr.sides]
            lc = LineCollection([], colors=cols or CENTRE_COLOUR, linewidths=bone_lw, zorder=2 + n * 0.01,
                                capstyle="round", joinstyle="round")
            ax.add_collection(lc)
            dots = None
            if len(tr.bones) == 0:  # a single joint: show it as a dot
                dots, = ax.plot([], [], "o", color=cols[0] if cols else CENTRE_COLOUR, ms=bone_lw * 3, zorder=3)
            self.bones.append((lc, dots))
            if scene.joint_names and n == 0:
                fs = max(lay.title_px * 0.55, 4.0) * pt
                self.name_texts = [ax.text(0, 0, nm, fontsize=fs, color="#555555", zorder=4, clip_on=True)
                                   for nm in tr.names]
        title = "" if scene.overlay and len(tracks) > 1 else scene.tracks[tracks[0]].label
        ax.text(s / 2, s - lay.title_px * 0.45, title, ha="center", va="top", fontsize=lay.title_px * pt,
                color="#111111", clip_on=True)
        if scene.overlay and len(tracks) > 1:
            ax.legend(handles=handles, loc="upper left", fontsize=lay.title_px * 0.8 * pt, frameon=False,
                      borderaxespad=0.2, handlelength=1.2, labelspacing=0.2)
        self.time_text = ax.text(lay.time_px * 0.4, lay.time_px * 0.4, "", ha="left", va="bottom",
                                 fontsize=lay.time_px * pt, color="#777777")

    def draw(self, k: int, t: float) -> np.ndarray:
        sc = self.scene
        self.grid.set_segments(sc.grid_segments(self.panel, k))
        for ti, (lc, dots) in zip(self.track_ids, self.bones):
            tr = sc.tracks[ti]
            p = tr.pixels[k]
            lc.set_segments(np.stack([p[tr.bones[:, 0]], p[tr.bones[:, 1]]], 1) if len(tr.bones) else [])
            if dots is not None:
                dots.set_data(p[:, 0], p[:, 1])
        if self.name_texts:
            p = sc.tracks[self.track_ids[0]].pixels[k]
            for txt, xy in zip(self.name_texts, p):
                txt.set_position((xy[0] + 2, xy[1] + 1))
        self.time_text.set_text(f"{t:.2f} s")
        self.canvas.draw()
        buf = np.asarray(self.canvas.buffer_rgba())
        img = buf[..., :3]
        s = sc.size
        if img.shape[:2] != (s, s):  # never with a power-of-two dpi; kept as a guard
            fixed = np.full((s, s, 3), 255, np.uint8)
            h, w = min(s, img.shape[0]), min(s, img.shape[1])
            fixed[:h, :w] = img[:h, :w]
            img = fixed
        return np.ascontiguousarray(img)

    def close(self):
        self.fig.clear()


# ---------------------------------------------------------------------------------------- helpers


def _check_number(name, value, lo, hi, integer=False):
    try:
        ok = (float(value) == int(value)) if integer else math.isfinite(float(value))
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or not lo <= float(value) <= hi:
        kind = "an integer" if integer else "a number"
        raise PreviewError(f"{name} must be {kind} from {lo:g} to {hi:g}, got {value!r}")


def _view_matrix() -> np.ndarray:
    """Camera-frame -> view rows (u right, v up, w towards the viewer): turn, then look down."""
    a, e = math.radians(AZIMUTH), math.radians(ELEVATION)
    ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    rx = np.array([[1, 0, 0], [0, math.cos(e), -math.sin(e)], [0, math.sin(e), math.cos(e)]])
    return rx @ ry


def _follow_camera(m: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed trajectory-joint position ``(N, 3)`` and heading yaw ``(N,)`` at ``times``."""
    tj = trajectory_joint(m.skeleton)
    parents = m.skeleton.parents
    chain = [tj]
    while parents[chain[-1]] >= 0:
        chain.append(int(parents[chain[-1]]))
    t = m.n_frames
    pos = np.zeros((t, 3))
    q = np.zeros((t, 4))
    q[:, 0] = 1.0
    for a in reversed(chain):
        pos = pos + rot.rotate(q, m.translations[:, a])
        q = rot.multiply(q, m.rotations[:, a])
    yaw = _facing_yaw(m, tj, pos, q)
    win = max(1, int(round(SMOOTH_S / m.frame_time))) | 1  # odd: centred, no lag
    if win > 1 and t > 1:
        pos = np.stack([_smooth(pos[:, 0], win), pos[:, 1], _smooth(pos[:, 2], win)], -1)
        yaw = _smooth(yaw, win)
    f = np.clip(times / m.frame_time, 0, t - 1)
    grid = np.arange(t)
    return (np.stack([np.interp(f, grid, pos[:, i]) for i in range(3)], -1), np.interp(f, grid, yaw))


def _facing_yaw(m: Motion, tj: int, pos: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Unwrapped facing angle ``(T,)`` about +Y of the trajectory joint (0 = facing +Z).

    From the hips' left-to-right line where the trajectory joint has a left and a right child (the
    facing is then perpendicular to it, horizontal): unlike the swing-twist heading of the joint's
    rotation, that does not swing when the character bends over, and it does not depend on the
    joint's rest orientation (Bandai-Namco's hips carry a 90-degree one, so a bow reads as a
    50-degree turn). Frames where that line is close to vertical take the angle from their
    neighbours. Without a left/right pair: ``rotations.yaw_angle`` of the joint's rotation.
    """
    sk = m.skeleton
    kids = [j for j, p in enumerate(sk.parents) if p == tj]
    left = [j for j in kids if limb_side(sk.names[j]) > 0]
    right = [j for j in kids if limb_side(sk.names[j]) < 0]
    t = len(pos)
    if left and right:
        def child_pos(js):
            return pos + rot.rotate(q, m.translations[:, js].mean(axis=1))
        across = child_pos(left) - child_pos(right)
        horizontal = np.hypot(across[:, 0], across[:, 2])
        valid = horizontal > 0.3 * np.linalg.norm(across, axis=-1)
        if valid.any():
            # facing = across x up: (ax, 0, az) x (0, 1, 0) = (-az, 0, ax)
            ang = np.arctan2(-across[:, 2], across[:, 0])
            ang_v = np.unwrap(ang[valid]) if valid.sum() > 1 else ang[valid]
            return np.interp(np.arange(t), np.flatnonzero(valid), ang_v)
    yaw = rot.yaw_angle(q)
    return np.unwrap(yaw) if t > 1 else yaw


def _smooth(x: np.ndarray, win: int) -> np.ndarray:
    """Centred moving average (edges padded with the end values)."""
    half = win // 2
    pad = np.pad(x, (half, win - 1 - half), mode="edge")
    c = np.cumsum(np.concatenate([[0.0], pad]))
    return (c[win:] - c[:-win]) / win


def _body_joints(sk) -> np.ndarray:
    """Joints to draw: all but the ancestors of the trajectory joint when that joint has position
    channels of its own (Bandai-Namco's ``joint_Root``: a ground marker, not a body part, joined to
    the hips by a "bone" that stretches as the character moves)."""
    tj = trajectory_joint(sk)
    hidden = set()
    if any(c.endswith("position") for c in sk.channels[tj]):
        p = sk.parents[tj]
        while p >= 0:
            hidden.add(int(p))
            p = sk.parents[p]
    return np.array([j for j in range(sk.n_joints) if j not in hidden], dtype=np.int64)


def _joint_sides(names: Sequence[str], parents: np.ndarray) -> np.ndarray:
    """Side of every joint: its own name's, else its nearest sided ancestor's."""
    out = np.zeros(len(names), dtype=np.int64)
    for j, nm in enumerate(names):
        s = limb_side(nm)
        if s == 0 and parents[j] >= 0:
            s = out[parents[j]]
        out[j] = s
    return out


def _nice(x: float) -> float:
    """The smallest of 1, 2, 5 times a power of ten that is at least ``x`` (x > 0)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    p = 10.0 ** math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * p >= x * (1 - 1e-9):
            return m * p
    return 10.0 * p


def _shade(colour: str, factor: float) -> tuple[float, float, float]:
    """``colour`` darkened (factor < 1) or blended towards white (factor > 1)."""
    from matplotlib.colors import to_rgb

    r = np.array(to_rgb(colour))
    r = r * factor if factor <= 1 else r + (1 - r) * min(factor - 1, 1.0)
    return tuple(float(v) for v in np.clip(r, 0, 1))


def _sheet(scene: _Scene) -> np.ndarray:
    """Contact sheet: row r = panel r of every frame, left to right in time."""
    s, n = scene.size, len(scene.times)
    sheet = np.empty((scene.n_panels * s, n * s, 3), np.uint8)
    for k, fr in enumerate(scene.iter_frames()):
        for r in range(scene.n_panels):
            sheet[r * s:(r + 1) * s, k * s:(k + 1) * s] = fr[:, r * s:(r + 1) * s]
    return sheet


# ---------------------------------------------------------------------------------------- writing


def _atomic_save(out: Path, write) -> None:
    """``write(tmp_path)`` into a temporary file beside ``out``, then rename it into place."""
    with atomic_path(out, suffix=out.suffix) as tmp:
        write(str(tmp))


def _save_png(img: np.ndarray, tmp: str) -> None:
    from PIL import Image

    Image.fromarray(img).save(tmp, format="PNG", optimize=False)


def _write_gif(out: Path, scene: _Scene) -> int:
    """Write the GIF; returns the mean display time of a frame in ms."""
    from PIL import Image

    images = []
    palette = None
    for fr in scene.iter_frames():
        im = Image.fromarray(fr)
        if palette is None:
            palette = im.quantize(colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            images.append(palette)
        else:
            images.append(im.quantize(palette=palette, dither=Image.Dither.NONE))
    # GIF delays are whole centiseconds: alternate them (60, 70, 70, 60, ...) so that the clip plays
    # at its real speed on average (viewers treat delays under 20 ms as 100 ms: at least 20)
    period_cs = max(100.0 * scene.step / scene.fps, 2.0)
    ends = np.rint(period_cs * np.arange(len(images) + 1))
    duration = [int(10 * max(d, 1)) for d in np.diff(ends)]

    def write(tmp):
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0,
                       optimize=False)

    _atomic_save(out, write)
    return int(round(float(np.mean(duration))))


def _write_mp4(out: Path, scene: _Scene) -> tuple[int, int]:
    iio = _mp4_module()
    # H.264 in yuv420p needs even sides: pad with the background
    w, h = scene.width + scene.width % 2, scene.height + scene.height % 2

    def write(tmp):
        writer = iio.write_frames(tmp, (w, h), fps=scene.fps / scene.step, codec="libx264", pix_fmt_in="rgb24",
                                  pix_fmt_out="yuv420p", macro_block_size=1, quality=7,
                                  output_params=["-f", "mp4"])
        writer.send(None)
        try:
            for fr in scene.iter_frames():
                if fr.shape[:2] != (h, w):
                    pad = np.full((h, w, 3), 255, np.uint8)
                    pad[:fr.shape[0], :fr.shape[1]] = fr
                    fr = pad
                writer.send(np.ascontiguousarray(fr))
        finally:
            writer.close()

    _atomic_save(out, write)
    return w, h
