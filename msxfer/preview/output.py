"""The output files of a preview: the checks of the path, and the GIF, MP4 and PNG writers.

Each file is written atomically (``fileio.atomic_path``: a temporary file in the output folder,
then ``os.replace``): a GIF (Pillow, one palette for all frames, looping, delays in whole
centiseconds that keep the clip's real speed on average), an MP4 (H.264, only with the
``imageio-ffmpeg`` package) or a PNG contact sheet (one row per panel, frames left to right).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fileio import atomic_path
from .drawing import iter_frames
from .scene import PreviewError, Scene

FORMATS = (".gif", ".mp4", ".png")


def check_output(out: Path) -> str:
    """The format of ``out`` (``.gif``, ``.mp4`` or ``.png``), checked before anything is read or drawn:
    ``PreviewError`` for another extension, a missing folder, a folder, or MP4 without its encoder."""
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


def _mp4_module():
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise PreviewError("MP4 output needs the imageio-ffmpeg package (pip install imageio-ffmpeg), "
                           "which ships its own ffmpeg; or write a .gif") from None
    return imageio_ffmpeg


def contact_sheet(scene: Scene) -> np.ndarray:
    """Contact sheet: row r = panel r of every frame, left to right in time."""
    s, n = scene.size, len(scene.times)
    sheet = np.empty((scene.n_panels * s, n * s, 3), np.uint8)
    for k, fr in enumerate(iter_frames(scene)):
        for r in range(scene.n_panels):
            sheet[r * s:(r + 1) * s, k * s:(k + 1) * s] = fr[:, r * s:(r + 1) * s]
    return sheet


def write_png(out: Path, scene: Scene) -> tuple[int, int]:
    """Write the contact sheet (``contact_sheet``) as a PNG; returns its ``(width, height)`` in pixels."""
    sheet = contact_sheet(scene)
    height, width = sheet.shape[:2]
    _atomic_save(out, lambda tmp: _save_png(sheet, tmp))
    return width, height


def _atomic_save(out: Path, write) -> None:
    """``write(tmp_path)`` into a temporary file beside ``out``, then rename it into place."""
    with atomic_path(out, suffix=out.suffix) as tmp:
        write(str(tmp))


def _save_png(img: np.ndarray, tmp: str) -> None:
    from PIL import Image

    Image.fromarray(img).save(tmp, format="PNG", optimize=False)


def write_gif(out: Path, scene: Scene) -> int:
    """Write the GIF; returns the mean display time of a frame in ms."""
    from PIL import Image

    images = []
    palette = None
    for fr in iter_frames(scene):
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


def write_mp4(out: Path, scene: Scene) -> tuple[int, int]:
    """Write the MP4 (H.264, odd sides padded to even with white); returns its ``(width, height)``."""
    iio = _mp4_module()
    # H.264 in yuv420p needs even sides: pad with the background
    w, h = scene.width + scene.width % 2, scene.height + scene.height % 2

    def write(tmp):
        writer = iio.write_frames(tmp, (w, h), fps=scene.fps / scene.step, codec="libx264", pix_fmt_in="rgb24",
                                  pix_fmt_out="yuv420p", macro_block_size=1, quality=7,
                                  output_params=["-f", "mp4"])
        writer.send(None)
        try:
            for fr in iter_frames(scene):
                if fr.shape[:2] != (h, w):
                    pad = np.full((h, w, 3), 255, np.uint8)
                    pad[:fr.shape[0], :fr.shape[1]] = fr
                    fr = pad
                writer.send(np.ascontiguousarray(fr))
        finally:
            writer.close()

    _atomic_save(out, write)
    return w, h
