"""The drawing of a preview with matplotlib (Agg): one canvas per panel, 2-D lines in pixels.

``iter_frames(scene)`` yields the frames of a ``scene.Scene``; a ``Panel`` is one square canvas whose
artists (ground grid, bones, joint names, title, legend, time) are updated frame by frame. Left limbs
are drawn blue, right limbs red, the rest dark grey; overlaid motions each get a colour of
``OVERLAY_COLOURS``, darker on the left and lighter on the right.
"""
from __future__ import annotations

from typing import Iterator

import numpy as np

from .scene import Scene

_DPI = 128  # a power of two: size / dpi is exact, so the canvas is exactly size x size pixels

LEFT_COLOUR = "#1f5fbf"
RIGHT_COLOUR = "#d0342c"
CENTRE_COLOUR = "#333333"
GRID_COLOUR = "#c8c8c8"
BACKGROUND = "#ffffff"
OVERLAY_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def iter_frames(scene: Scene) -> Iterator[np.ndarray]:
    """Frames ``(size, P * size, 3)`` uint8 of ``scene``, one per preview time."""
    panels = [Panel(scene, [i] if not scene.overlay else list(range(len(scene.tracks))), i)
              for i in range(scene.n_panels)]
    try:
        for k, t in enumerate(scene.times):
            yield np.concatenate([p.draw(k, t) for p in panels], axis=1)
    finally:
        for p in panels:
            p.close()


class Panel:
    """One matplotlib Agg canvas of ``size x size`` pixels, its artists updated frame by frame."""

    def __init__(self, scene: Scene, tracks: list[int], panel: int):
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


def _shade(colour: str, factor: float) -> tuple[float, float, float]:
    """``colour`` darkened (factor < 1) or blended towards white (factor > 1)."""
    from matplotlib.colors import to_rgb

    r = np.array(to_rgb(colour))
    r = r * factor if factor <= 1 else r + (1 - r) * min(factor - 1, 1.0)
    return tuple(float(v) for v in np.clip(r, 0, 1))
