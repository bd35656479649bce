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
``geometry.AZIMUTH`` degrees about +Y and raised ``geometry.ELEVATION`` degrees) maps world points
to the panel's pixels, and matplotlib (Agg) draws 2-D lines. The camera either follows the character
(``follow``: it moves with the trajectory joint, ``features.trajectory_joint``, and turns with its
heading, both smoothed over ``geometry.SMOOTH_S`` seconds so that the gait's sway does not shake the
picture; the grid scrolls underneath) or stays fixed in the world, framing the whole clip. One scale
fits the bounding box of all frames of all motions (in the camera's frame) into the panel.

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

The parts: ``geometry`` (joint sides, the joints drawn, the camera), ``scene`` (the request checked,
the motions sampled and projected to pixels), ``drawing`` (matplotlib canvases, frame by frame) and
``output`` (the output path checked, the GIF, MP4 and PNG writers).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ..motion import Motion
from .drawing import iter_frames
from .output import check_output, write_gif, write_mp4, write_png
from .scene import PreviewError, Scene

__all__ = ["PreviewError", "frames", "render", "render_files"]


def render(motions: Sequence[Motion], labels: Sequence[str] | None, out: str | os.PathLike, *, fps: float = 15,
           size: int = 320, overlay: bool = False, follow: bool = True, joint_names: bool = False,
           max_frames: int = 300, every: int | None = None) -> dict:
    """Write a preview of ``motions`` to ``out`` (.gif, .mp4 or .png contact sheet); returns info.

    ``labels``: one title per motion (None: the file names). ``size``: pixels of one square panel
    (a GIF/MP4 frame is ``len(motions) * size`` wide, ``size`` high; one panel with ``overlay``).
    ``every``: keep every ``every``-th preview frame (for a sheet, the default gives about
    ``scene.SHEET_COLUMNS`` per row). Info: ``output``, ``format``, ``frames`` (rendered time steps),
    ``source_frames`` (per motion), ``subsampled``, ``note``, ``size`` ``[width, height]`` in
    pixels, ``frame_ms`` (GIF/MP4 display time of a frame), ``duration_s``, ``panels``.
    """
    out = Path(out)
    fmt = check_output(out)
    scene = Scene(motions, labels, fps=fps, size=size, overlay=overlay, follow=follow, joint_names=joint_names,
                  max_frames=max_frames, every=every, sheet=fmt == ".png")
    frame_ms = scene.frame_ms
    note = scene.note
    if fmt == ".gif":
        frame_ms = write_gif(out, scene)
        if scene.fps / scene.step > 50:
            note = "; ".join(x for x in (note, "a GIF plays at most 50 frames per second: lower --fps") if x)
        width, height = scene.width, scene.height
    elif fmt == ".mp4":
        width, height = write_mp4(out, scene)
    else:
        width, height = write_png(out, scene)
    return dict(output=str(out), format=fmt[1:], frames=len(scene.times), source_frames=scene.source_frames,
                subsampled=scene.subsampled, note=note, size=[int(width), int(height)],
                frame_ms=frame_ms, duration_s=round(scene.duration, 6), panels=scene.n_panels)


def frames(motions: Sequence[Motion], labels: Sequence[str] | None = None, *, fps: float = 15, size: int = 320,
           overlay: bool = False, follow: bool = True, joint_names: bool = False, max_frames: int = 300,
           every: int | None = None) -> np.ndarray:
    """The animation frames ``(N, size, P * size, 3)`` uint8 (P panels: the motions, or 1 overlaid)."""
    scene = Scene(motions, labels, fps=fps, size=size, overlay=overlay, follow=follow, joint_names=joint_names,
                  max_frames=max_frames, every=every, sheet=False)
    return np.stack(list(iter_frames(scene)))


def render_files(paths: Sequence[str | os.PathLike], out: str | os.PathLike, labels: Sequence[str] | None = None,
                 **options) -> dict:
    """``render`` of BVH files (``BvhError`` for an unreadable one); labels default to the file names."""
    from ..bvh import read_bvh

    if labels is not None and len(labels) != len(paths):
        raise PreviewError(f"{len(labels)} labels for {len(paths)} files; give one label per file")
    check_output(Path(out))  # before reading anything
    motions = [read_bvh(p) for p in paths]
    labels = list(labels) if labels is not None else [Path(p).stem for p in paths]
    return render(motions, labels, out, **options)
