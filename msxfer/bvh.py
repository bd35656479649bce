"""BVH reading and writing, float64, numpy only.

The reader keeps the file's hierarchy text verbatim so that the writer regenerates only the motion
block: names, offsets, channel layout, End Sites, indentation, line endings and the ``Frame Time``
text of the input come back exactly.

What is accepted beyond the strict format: CRLF / CR / mixed line ends, tabs and repeated spaces, a
UTF-8 byte-order mark, scientific notation, ``Frame Time: .0083333``, channel names in any letter
case (``ZPosition``), 0-frame files, ``{`` on the joint's own line, and exactly one extra frame line
beyond the declared count (written by some exporters; it is dropped, with the declared count kept).
Everything else that is not a well-formed BVH raises ``BvhError`` naming the file, the line and the
problem.

bvhio (https://github.com/Wasserwecken/bvhio) is used only in the tests, as an independent oracle.
"""
from __future__ import annotations

import io
import os
import re
import warnings
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import rotations as rot
from .motion import POSITION_CHANNELS, ROTATION_CHANNELS, Motion, Skeleton

_CANONICAL = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_NEWLINE = re.compile(r"\r\n|\r|\n")
_WRITE_ROWS = 4096


class BvhError(ValueError):
    """A file that is not a readable BVH; the message names the file, the line and the problem."""


@dataclass(frozen=True)
class BvhSource:
    """What the writer needs to reproduce a file's header: verbatim hierarchy text up to and
    including the ``MOTION`` line, the literal ``Frame Time`` value and the line ending."""

    header: str
    frame_time_text: str
    newline: str
    path: str = ""


class _Lines:
    """Lazy line cursor over a text with 1-based line numbers, for error messages."""

    def __init__(self, text: str, path: str):
        self.text = text
        self.path = path
        self.pos = 0  # character offset of the next unread line
        self.i = 0  # number of lines consumed

    def error(self, msg: str, line: int | None = None) -> BvhError:
        n = self.i if line is None else line
        where = f", line {n}" if n else ""
        return BvhError(f"{self.path}{where}: {msg}")

    def next_tokens(self) -> list[str]:
        """Tokens of the next non-blank line; raises at end of file."""
        while self.pos < len(self.text):
            m = _NEWLINE.search(self.text, self.pos)
            end, nxt = (m.start(), m.end()) if m else (len(self.text), len(self.text))
            toks = self.text[self.pos:end].split()
            self.pos = nxt
            self.i += 1
            if toks:
                return toks
        raise BvhError(f"{self.path}: unexpected end of file after line {self.i}")


def read_bvh(path: str | os.PathLike) -> Motion:
    """Read a BVH file into a ``Motion`` (rotations as quaternions, translations in file units)."""
    path = str(path)
    try:
        data = Path(path).read_bytes()
    except IsADirectoryError:
        raise BvhError(f"{path}: is a directory, not a BVH file") from None
    except OSError as e:
        raise BvhError(f"{path}: cannot read ({e.strerror or e})") from None
    return parse_bvh(data, path)


def parse_bvh(data: bytes | str, path: str = "<string>") -> Motion:
    """Parse BVH content (bytes or text); ``path`` is used in error messages."""
    text = _decode(data, path)
    lines = _Lines(text, path)
    skeleton = _parse_hierarchy(lines)
    header_end = lines.pos
    n_frames, ft_text, frame_time = _parse_motion_header(lines)
    values = _parse_frames(lines, n_frames, sum(len(c) for c in skeleton.channels))
    rotations, translations = channels_to_pose(skeleton, values)
    source = BvhSource(text[:header_end], ft_text, _dominant_newline(text), path)
    return Motion(skeleton, rotations, translations, frame_time, source)


def _decode(data: bytes | str, path: str) -> str:
    if isinstance(data, str):
        text = data
    else:
        if b"\x00" in data:
            raise BvhError(f"{path}: binary data (NUL bytes), not a BVH text file")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise BvhError(f"{path}: not UTF-8 text (invalid byte at offset {e.start})") from None
    if text.startswith("\ufeff"):
        text = text[1:]
    if not text.strip():
        raise BvhError(f"{path}: empty file")
    return text


def _parse_hierarchy(lines: _Lines) -> Skeleton:
    toks = lines.next_tokens()
    if toks[0].upper() != "HIERARCHY":
        raise lines.error(f"not a BVH file: expected 'HIERARCHY', found {toks[0][:40]!r}")
    toks = lines.next_tokens()
    if toks[0].upper() != "ROOT":
        raise lines.error(f"expected 'ROOT', found {toks[0][:40]!r}")
    names, parents, offsets, channels = [], [], [], []
    _parse_joint(lines, toks, -1, names, parents, offsets, channels)
    toks = lines.next_tokens()
    if toks[0].upper() == "ROOT":
        raise lines.error("more than one ROOT; msxfer reads single-skeleton files only")
    if toks[0].upper() != "MOTION":
        raise lines.error(f"expected 'MOTION' after the hierarchy, found {toks[0][:40]!r}")
    return Skeleton(tuple(names), np.array(parents, dtype=np.int64),
                    np.array(offsets, dtype=np.float64).reshape(-1, 3), tuple(channels))


def _joint_name(lines: _Lines, toks: list[str]) -> tuple[str, bool]:
    rest = toks[1:]
    brace = bool(rest) and rest[-1] == "{"
    if brace:
        rest = rest[:-1]
    if not rest:
        raise lines.error(f"{toks[0]} without a name")
    return " ".join(rest), brace


def _parse_joint(lines, toks, parent, names, parents, offsets, channels) -> None:
    name, brace = _joint_name(lines, toks)
    if name in names:
        raise lines.error(f"duplicate joint name {name!r}")
    line_no = lines.i
    if not brace:
        _expect_brace(lines)
    index = len(names)
    names.append(name)
    parents.append(parent)
    offsets.append(None)
    channels.append(None)
    while True:
        toks = lines.next_tokens()
        key = toks[0].upper()
        if key == "OFFSET":
            if offsets[index] is not None:
                raise lines.error(f"joint {name!r} has a second OFFSET")
            offsets[index] = _parse_offset(lines, toks)
        elif key == "CHANNELS":
            if channels[index] is not None:
                raise lines.error(f"joint {name!r} has a second CHANNELS line")
            channels[index] = _parse_channels(lines, toks, name)
        elif key == "JOINT":
            _check_joint_ready(lines, name, offsets[index], channels[index], line_no)
            _parse_joint(lines, toks, index, names, parents, offsets, channels)
        elif key == "END":
            _parse_end_site(lines, toks)
        elif key == "}":
            _check_joint_ready(lines, name, offsets[index], channels[index], line_no)
            return
        else:
            raise lines.error(f"unexpected {toks[0][:40]!r} in joint {name!r}")


def _check_joint_ready(lines, name, offset, chans, line_no) -> None:
    if offset is None:
        raise lines.error(f"joint {name!r} (line {line_no}) has no OFFSET")
    if chans is None:
        raise lines.error(f"joint {name!r} (line {line_no}) has no CHANNELS line")


def _expect_brace(lines: _Lines) -> None:
    toks = lines.next_tokens()
    if toks != ["{"]:
        raise lines.error(f"expected '{{', found {' '.join(toks)[:40]!r}")


def _parse_offset(lines: _Lines, toks: list[str]) -> list[float]:
    if len(toks) != 4:
        raise lines.error(f"OFFSET needs 3 numbers, found {len(toks) - 1}")
    try:
        values = [float(t) for t in toks[1:]]
    except ValueError:
        raise lines.error(f"OFFSET values are not numbers: {' '.join(toks[1:])[:60]!r}") from None
    if not all(np.isfinite(values)):
        raise lines.error("OFFSET contains NaN or infinity")
    return values


def _parse_channels(lines: _Lines, toks: list[str], name: str) -> tuple[str, ...]:
    try:
        n = int(toks[1]) if len(toks) > 1 else -1
    except ValueError:
        n = -1
    if n < 0 or len(toks) - 2 != n:
        raise lines.error(f"CHANNELS of joint {name!r} declares {toks[1] if len(toks) > 1 else '?'} "
                          f"channels but names {len(toks) - 2}")
    chans = []
    for t in toks[2:]:
        c = _CANONICAL.get(t.lower())
        if c is None:
            raise lines.error(f"unknown channel {t!r} in joint {name!r} "
                              "(expected X/Y/Z position or rotation)")
        if c in chans:
            raise lines.error(f"channel {t!r} appears twice in joint {name!r}")
        chans.append(c)
    n_rot = sum(c in ROTATION_CHANNELS for c in chans)
    if n_rot not in (0, 3):
        raise lines.error(f"joint {name!r} has {n_rot} rotation channels; msxfer reads 0 or 3")
    return tuple(chans)


def _parse_end_site(lines: _Lines, toks: list[str]) -> None:
    if len(toks) < 2 or toks[1].upper() != "SITE" or len(toks) > 3 or (len(toks) == 3 and toks[2] != "{"):
        raise lines.error(f"expected 'End Site', found {' '.join(toks)[:40]!r}")
    if len(toks) == 2:
        _expect_brace(lines)
    toks = lines.next_tokens()
    if toks[0].upper() != "OFFSET":
        raise lines.error("End Site without OFFSET")
    _parse_offset(lines, toks)
    toks = lines.next_tokens()
    if toks != ["}"]:
        raise lines.error(f"expected '}}' closing End Site, found {' '.join(toks)[:40]!r}")


def _parse_motion_header(lines: _Lines) -> tuple[int, str, float]:
    toks = _header_field(lines, "Frames:")
    try:
        n_frames = int(toks)
    except ValueError:
        raise lines.error(f"'Frames:' is not a whole number: {toks[:40]!r}") from None
    if n_frames < 0:
        raise lines.error(f"negative frame count {n_frames}")
    ft_text = _header_field(lines, "Frame Time:")
    try:
        frame_time = float(ft_text)
    except ValueError:
        raise lines.error(f"'Frame Time:' is not a number: {ft_text[:40]!r}") from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise lines.error(f"'Frame Time: {ft_text}' must be a positive number of seconds")
    return n_frames, ft_text, frame_time


def _header_field(lines: _Lines, label: str) -> str:
    toks = lines.next_tokens()
    joined = " ".join(toks)
    if not joined.lower().startswith(label.lower()):
        raise lines.error(f"expected {label!r}, found {joined[:40]!r}")
    value = joined[len(label):].strip()
    if not value or len(value.split()) != 1:
        raise lines.error(f"{label!r} needs one value, found {value[:40]!r}")
    return value


def _parse_frames(lines: _Lines, n_frames: int, n_channels: int) -> np.ndarray:
    """Frame values ``(T, C)``; numpy's C parser on the whole block, a slow pass only to name an error."""
    block = lines.text[lines.pos:]
    values = None
    if block.strip() and n_channels:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                values = np.loadtxt(io.StringIO(block), dtype=np.float64, ndmin=2, comments=None)
        except ValueError:
            values = None
        if values is not None and (values.shape[1] != n_channels or not np.all(np.isfinite(values))):
            values = None
    elif not block.strip():
        values = np.zeros((0, n_channels))
    if values is None:
        _locate_bad_line(lines, block, n_channels)
    if values.shape[0] < n_frames:
        raise lines.error(f"declares {n_frames} frames but has {values.shape[0]} frame lines",
                          lines.i + values.shape[0] + 1)
    if values.shape[0] > n_frames + 1:
        raise lines.error(f"declares {n_frames} frames but has {values.shape[0]} frame lines")
    return values[:n_frames]


def _locate_bad_line(lines: _Lines, block: str, n_channels: int) -> None:
    for k, line in enumerate(_NEWLINE.split(block)):
        toks = line.split()
        if not toks:
            continue
        line_no = lines.i + k + 1
        if len(toks) != n_channels:
            raise lines.error(f"frame line has {len(toks)} values, the channels declare {n_channels}",
                              line_no)
        try:
            row = [float(t) for t in toks]
        except ValueError:
            bad = next(t for t in toks if not _is_float(t))
            raise lines.error(f"not a number: {bad[:40]!r}", line_no) from None
        if not all(np.isfinite(row)):
            raise lines.error("NaN or infinite value in frame data", line_no)
    raise lines.error("frame data could not be read")


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _dominant_newline(text: str) -> str:
    crlf = text.count("\r\n")
    lf = text.count("\n") - crlf
    cr = text.count("\r") - crlf
    return max((crlf, "\r\n"), (lf, "\n"), (cr, "\r"))[1]


def channels_to_pose(skeleton: Skeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Channel values ``(T, C)`` (degrees, file units) -> rotations ``(T, J, 4)``, translations ``(T, J, 3)``."""
    t, j = values.shape[0], skeleton.n_joints
    rotations = np.zeros((t, j, 4))
    rotations[..., 0] = 1.0
    translations = np.broadcast_to(skeleton.offsets, (t, j, 3)).copy()
    col = 0
    for k, chans in enumerate(skeleton.channels):
        cols = {c: col + i for i, c in enumerate(chans)}
        col += len(chans)
        for axis, c in enumerate(POSITION_CHANNELS):
            if c in cols:
                translations[:, k, axis] = values[:, cols[c]]
        order = skeleton.rotation_order(k)
        if order:
            angles = np.radians(values[:, [cols[a + "rotation"] for a in order]])
            rotations[:, k] = rot.euler_to_quat(angles, order)
    return rotations, translations


def pose_to_channels(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Inverse of ``channels_to_pose``: channel values ``(T, C)``, Euler angles continuous in time."""
    cols = []
    for k, chans in enumerate(skeleton.channels):
        order = skeleton.rotation_order(k)
        euler = None
        if order:
            euler = np.degrees(rot.unwrap_euler(rot.quat_to_euler(rotations[:, k], order), axis=0))
        for c in chans:
            if c in POSITION_CHANNELS:
                cols.append(translations[:, k, POSITION_CHANNELS.index(c)])
            else:
                cols.append(euler[:, order.index(c[0])])
    if not cols:
        return np.zeros((rotations.shape[0], 0))
    return np.stack(cols, axis=-1)


def format_bvh(motion: Motion) -> str:
    """The BVH text of ``motion``, with its source file's header when it has one."""
    values = pose_to_channels(motion.skeleton, motion.rotations, motion.translations)
    if not np.all(np.isfinite(values)):
        raise BvhError("refusing to write NaN or infinite values")
    src = motion.source if isinstance(motion.source, BvhSource) else None
    nl = src.newline if src else "\n"
    header = src.header if src else _hierarchy_text(motion.skeleton) + "MOTION\n"
    ft = src.frame_time_text if src and abs(float(src.frame_time_text) - motion.frame_time) < 1e-12 \
        else f"{motion.frame_time:.10g}"
    parts = [header, f"Frames: {motion.n_frames}{nl}", f"Frame Time: {ft}{nl}"]
    parts.extend(_format_rows(values, nl))
    return "".join(parts)


def _format_rows(values: np.ndarray, nl: str):
    """Yield the motion block in pieces; one ``%`` per piece keeps formatting in C."""
    if values.size == 0:
        return
    row = " ".join(["%.6f"] * values.shape[1]) + nl
    for start in range(0, values.shape[0], _WRITE_ROWS):
        piece = values[start:start + _WRITE_ROWS]
        yield (row * piece.shape[0]) % tuple(piece.ravel().tolist())


def write_bvh(path: str | os.PathLike, motion: Motion) -> None:
    """Write ``motion`` to ``path`` atomically: the file appears whole or not at all."""
    text = format_bvh(motion)
    atomic_write_text(path, text)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _hierarchy_text(skeleton: Skeleton) -> str:
    """A fresh hierarchy for a skeleton that has no source file (End Sites at a tenth of the bone)."""
    children = {j: [k for k, p in enumerate(skeleton.parents) if p == j] for j in range(skeleton.n_joints)}
    out = ["HIERARCHY\n"]

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        kind = "ROOT" if skeleton.parents[j] < 0 else "JOINT"
        out.append(f"{ind}{kind} {skeleton.names[j]}\n{ind}{{\n")
        o = skeleton.offsets[j]
        out.append(f"{ind}\tOFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}\n")
        chans = skeleton.channels[j]
        out.append(f"{ind}\tCHANNELS {len(chans)}{''.join(' ' + c for c in chans)}\n")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            out.append(f"{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET 0.000000 0.000000 0.000000\n{ind}\t}}\n")
        out.append(f"{ind}}}\n")

    emit(0, 0)
    return "".join(out)
