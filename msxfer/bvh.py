"""BVH reading and writing, float64, numpy only.

The reader keeps the file's hierarchy text verbatim so that the writer regenerates only the motion
block: names, offsets, channel layout, End Sites, indentation, line endings and the ``Frame Time``
text of the input come back exactly.

What is accepted beyond the strict format: CRLF / CR / mixed line ends, tabs and repeated spaces, a
UTF-8 byte-order mark, scientific notation, ``Frame Time: .0083333``, channel names in any letter
case (``ZPosition``), 0-frame files, ``{`` on the joint's own line, joint names with spaces or
colons, and exactly one extra frame line beyond the declared count (written by some exporters; it
is dropped, with the declared count kept). Everything else that is not a well-formed BVH raises
``BvhError`` naming the file, the line (where there is one) and the problem: empty or
whitespace-only files, binary or non-UTF-8 data, a truncated hierarchy or motion block, frame
lines with fewer or more values than the channels declare, fewer frames than declared or more than
one extra, NaN / infinite / non-numeric values, unknown channel names, duplicate joint names,
``Frame Time`` not a positive number, more than one ``ROOT``, and files that cannot be read.

Position channels replace the joint's OFFSET (as bvhio reads them); a joint without them is
translated by its OFFSET. Rotation channels are applied in the order the ``CHANNELS`` line lists
them (intrinsic, ``R = R_first @ R_second @ R_third``).

The writer puts each joint's Euler angles in its own channel order, continuous from frame to frame
(``rotations.continuous_euler``: no 360-degree or branch jumps) and exact next to gimbal lock, and
formats every value as ``'%.6f'`` does (``format_fixed6``, a vectorised formatter producing the
same text, ``-0.000000`` included). It reuses the source header only while the motion's skeleton
is the one that header describes, otherwise it writes a fresh hierarchy; a changed frame time is
written in full (``repr``). ``write_bvh`` is atomic: the file appears whole or not at all.

Speed and memory: numpy's C reader parses the frame lines straight from the bytes (for files over
1 MB straight from the file), a few thousand rows at a time, each piece converted at once, so a
long take's text or values are never held whole; the writer converts and formats in pieces too.
The parsed hierarchy is cached by its exact text (datasets share one skeleton), and Euler angles
are converted for all joints of one rotation order at once. A ``Frames:`` count larger than the
file's bytes can hold allocates nothing.

bvhio (https://github.com/Wasserwecken/bvhio) is used only in the tests, as an independent oracle.
"""
from __future__ import annotations

import functools
import io
import math
import os
import re
import warnings
from dataclasses import dataclass

import numpy as np

from . import rotations as rot
from .fileio import atomic_path
from .motion import POSITION_CHANNELS, ROTATION_CHANNELS, Motion, Skeleton

_CANONICAL = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_NEWLINE = re.compile(r"\r\n|\r|\n")
# a line that is exactly "MOTION": where a well-formed hierarchy ends (used for the header cache)
_MOTION_LINE = re.compile(r"MOTION[ \t]*(?:\r\n|\r|\n|\Z)")
_NON_SPACE_TEXT = re.compile(r"\S")
# the whitespace numpy's reader splits on (str.split() would also split at Unicode spaces)
_FIELD_SEP = re.compile(r"[ \t\x0b\x0c\x1c-\x1f]+")
# what numpy's reader accepts as a finite number (ASCII digits only: float() would take '١')
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
_BOM = b"\xef\xbb\xbf"
_HEADER_CACHE: dict[str, tuple[Skeleton, int]] = {}
_HEADER_CACHE_SIZE = 64
_CONVERT_ROWS = 1024  # frames per piece when converting rotations (bounds temporary memory)
_FORMAT_ROWS = 1024  # frames per piece when formatting text
_READ_ROWS = 4096  # frame lines per piece handed to numpy's reader
_HEAD_BYTES = 1 << 20  # files up to this size are read whole; beyond, the frames stream from disk
_QUARTER_DEG = np.pi / 720.0  # degrees -> quarter angle in radians


class BvhError(ValueError):
    """A file that is not a readable BVH; the message names the file, the line and the problem."""


class _EndOfText(BvhError):
    """The text ended where more was expected."""


@dataclass(frozen=True)
class BvhSource:
    """What the writer needs to reproduce a file's header: verbatim hierarchy text up to and
    including the ``MOTION`` line, the literal ``Frame Time`` value and the line ending.
    ``skeleton`` is the skeleton that header describes; the header is reused only for a motion
    with that same skeleton (otherwise a fresh hierarchy is written)."""

    header: str
    frame_time_text: str
    newline: str
    path: str = ""
    skeleton: Skeleton | None = None


class _Lines:
    """Lazy line cursor over a text with 1-based line numbers, for error messages."""

    def __init__(self, text: str, path: str):
        self.text = text
        self.path = path
        self.pos = 0  # character offset of the next unread line
        self.i = 0  # number of lines consumed
        # without a lone CR every line ends at "\n" (a CR before it is whitespace to split())
        n_cr = text.count("\r")
        self.lf_only = n_cr == 0 or n_cr == text.count("\r\n")

    def error(self, msg: str, line: int | None = None) -> BvhError:
        n = self.i if line is None else line
        where = f", line {n}" if n else ""
        return BvhError(f"{self.path}{where}: {msg}")

    def next_tokens(self) -> list[str]:
        """Tokens of the next non-blank line; raises at end of file."""
        text, n = self.text, len(self.text)
        while self.pos < n:
            if self.lf_only:
                end = text.find("\n", self.pos)
                end, nxt = (end, end + 1) if end >= 0 else (n, n)
            else:
                m = _NEWLINE.search(text, self.pos)
                end, nxt = (m.start(), m.end()) if m else (n, n)
            toks = text[self.pos:end].split()
            self.pos = nxt
            self.i += 1
            if toks:
                return toks
        raise _EndOfText(f"{self.path}: unexpected end of file after line {self.i}")


# ---------------------------------------------------------------------------------------- reading


def read_bvh(path: str | os.PathLike) -> Motion:
    """Read a BVH file into a ``Motion`` (rotations as quaternions, translations in file units)."""
    path = str(path)
    try:
        f = open(path, "rb")
    except IsADirectoryError:
        raise BvhError(f"{path}: is a directory, not a BVH file") from None
    except OSError as e:
        raise BvhError(f"{path}: cannot read ({e.strerror or e})") from None
    with f:
        try:
            head = f.read(_HEAD_BYTES)
            if len(head) < _HEAD_BYTES:
                return _parse([head], path)
            # a large file: parse the header from its first part and let numpy read the frames
            # straight from the file, so that the text is never held in memory
            return _parse_large(f, head, path)
        except OSError as e:
            raise BvhError(f"{path}: cannot read ({e.strerror or e})") from None


def parse_bvh(data: bytes | str, path: str = "<string>") -> Motion:
    """Parse BVH content (bytes or text); ``path`` is used in error messages."""
    return _parse([data], path)


class _MemoryBlock:
    """The frame block of content held in memory: ``raw[offset:]``."""

    def __init__(self, raw: bytes, offset: int):
        self.raw, self.offset = raw, offset

    def stream(self):
        s = io.BytesIO(self.raw)
        s.seek(self.offset)
        return s

    def data(self) -> bytes:
        return self.raw[self.offset:]

    def size(self) -> int:
        return len(self.raw) - self.offset


class _FileBlock:
    """The frame block of an open file, from byte ``offset`` to its end."""

    def __init__(self, f, offset: int):
        self.f, self.offset = f, offset

    def stream(self):
        self.f.seek(self.offset)
        return self.f

    def data(self) -> bytes:
        self.f.seek(self.offset)
        return self.f.read()

    def size(self) -> int:
        return os.fstat(self.f.fileno()).st_size - self.offset


def _parse(box: list, path: str) -> Motion:
    # the content travels in a list so that this function holds the only reference and can free
    # it once the numbers are parsed
    data = box.pop()
    if isinstance(data, str):
        text = data[1:] if data.startswith("\ufeff") else data
        raw, bom = None, 0
    else:
        raw = bytes(data)
        text, bom = _decode(raw, path)
    del data
    if _NON_SPACE_TEXT.search(text) is None:
        raise BvhError(f"{path}: empty file")
    lines = _Lines(text, path)
    header = _parse_header(lines)
    if raw is None:
        block = _MemoryBlock(text[lines.pos:].encode("utf-8"), 0)
    else:
        block = _MemoryBlock(raw, bom + _utf8_len(text, lines.pos))
    del text, raw, lines
    return _finish(header, block, path)


def _parse_large(f, head: bytes, path: str) -> Motion:
    cut = head.rfind(b"\n") + 1
    try:
        if not cut:
            raise _EndOfText
        text, bom = _decode(head[:cut], path)
        if _NON_SPACE_TEXT.search(text) is None:
            raise _EndOfText
        lines = _Lines(text, path)
        header = _parse_header(lines)
    except _EndOfText:  # the header does not end in the first part: read it all
        return _parse([head + f.read()], path)
    offset = bom + _utf8_len(text, lines.pos)
    del text, head, lines
    return _finish(header, _FileBlock(f, offset), path)


def _utf8_len(text: str, end: int) -> int:
    part = text[:end]
    return end if part.isascii() else len(part.encode("utf-8"))


@dataclass
class _Header:
    skeleton: Skeleton
    header_text: str
    n_frames: int
    frame_time_text: str
    frame_time: float
    newline: str
    start_line: int  # number of the last line before the frames


def _parse_header(lines: _Lines) -> _Header:
    skeleton = _hierarchy(lines)
    header_end = lines.pos
    n_frames, ft_text, frame_time = _parse_motion_header(lines)
    text = lines.text
    newline = _dominant_newline(text[:header_end] + text[lines.pos:lines.pos + 4096])
    return _Header(skeleton, text[:header_end], n_frames, ft_text, frame_time, newline, lines.i)


def _finish(h: _Header, block, path: str) -> Motion:
    rotations, translations = _read_frames(block, path, h)
    source = BvhSource(h.header_text, h.frame_time_text, h.newline, path, h.skeleton)
    return Motion(h.skeleton, rotations, translations, h.frame_time, source)


def _decode(raw: bytes, path: str) -> tuple[str, int]:
    if b"\x00" in raw:
        raise BvhError(f"{path}: binary data (NUL bytes), not a BVH text file")
    bom = len(_BOM) if raw.startswith(_BOM) else 0
    try:
        text = raw[bom:].decode("utf-8") if bom else raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, bom + e.start) + 1
        raise BvhError(f"{path}, line {line}: not UTF-8 text (invalid byte at offset "
                       f"{bom + e.start})") from None
    return text, bom


def _hierarchy(lines: _Lines) -> Skeleton:
    """Parse the hierarchy, or take it from the cache of hierarchies parsed before (exact text)."""
    end = _motion_line_end(lines.text)
    if end:
        hit = _HEADER_CACHE.get(lines.text[:end])
        if hit is not None:
            skeleton, n_lines = hit
            lines.pos, lines.i = end, n_lines
            return _copy_skeleton(skeleton)
    skeleton = _parse_hierarchy(lines)
    if len(_HEADER_CACHE) >= _HEADER_CACHE_SIZE:
        try:  # drop the oldest entry (tolerating another thread doing the same)
            _HEADER_CACHE.pop(next(iter(_HEADER_CACHE)), None)
        except (RuntimeError, StopIteration):
            pass
    _HEADER_CACHE[lines.text[:lines.pos]] = (_copy_skeleton(skeleton), lines.i)
    return skeleton


def _motion_line_end(text: str) -> int:
    """End (after its line break) of the first line that is exactly "MOTION", or 0."""
    at = text.find("MOTION")
    while at >= 0:
        line_start = max(text.rfind("\n", 0, at), text.rfind("\r", 0, at)) + 1
        m = _MOTION_LINE.match(text, at)
        if m is not None and not text[line_start:at].strip(" \t"):
            return m.end()
        at = text.find("MOTION", at + 6)
    return 0


def _copy_skeleton(sk: Skeleton) -> Skeleton:
    return Skeleton(sk.names, sk.parents.copy(), sk.offsets.copy(), sk.channels)


def _parse_hierarchy(lines: _Lines) -> Skeleton:
    toks = lines.next_tokens()
    if toks[0].upper() != "HIERARCHY" or len(toks) != 1:
        raise lines.error(f"not a BVH file: expected 'HIERARCHY', found {' '.join(toks)[:40]!r}")
    toks = lines.next_tokens()
    if toks[0].upper() != "ROOT":
        raise lines.error(f"expected 'ROOT', found {toks[0][:40]!r}")
    names, parents, offsets, channels = [], [], [], []
    _parse_joint(lines, toks, -1, names, parents, offsets, channels)
    toks = lines.next_tokens()
    if toks[0].upper() == "ROOT":
        raise lines.error("more than one ROOT; msxfer reads single-skeleton files only")
    if toks[0].upper() != "MOTION" or len(toks) != 1:
        raise lines.error(f"expected 'MOTION' after the hierarchy, found {' '.join(toks)[:40]!r}")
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
        elif key == "}" and len(toks) == 1:
            _check_joint_ready(lines, name, offsets[index], channels[index], line_no)
            return
        else:
            raise lines.error(f"unexpected {' '.join(toks)[:40]!r} in joint {name!r}")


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
    match = _NUMBER.match
    if not (match(toks[1]) and match(toks[2]) and match(toks[3])):
        raise lines.error(f"OFFSET values are not finite numbers: {' '.join(toks[1:])[:60]!r}")
    values = [float(toks[1]), float(toks[2]), float(toks[3])]
    if not (math.isfinite(values[0]) and math.isfinite(values[1]) and math.isfinite(values[2])):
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
            raise lines.error(f"unknown channel {t[:40]!r} in joint {name!r} "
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
    if not _NUMBER.match(ft_text):
        raise lines.error(f"'Frame Time:' is not a number: {ft_text[:40]!r}")
    frame_time = float(ft_text)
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


def _read_frames(block, path: str, h: _Header) -> tuple[np.ndarray, np.ndarray]:
    """Rotations and translations of the frame lines after ``Frame Time``.

    numpy's C reader parses the bytes where they are (in memory, or straight from the file) a
    piece of rows at a time, and each piece is converted at once, so the values of a long take are
    never all held. The output is sized by the declared count, but never beyond what the bytes can
    hold (a frame line takes at least two bytes per channel), so an absurd ``Frames:`` costs
    nothing. When a piece does not parse, or is not a block of finite numbers with one value per
    channel, a slow pass over the text names the bad line.
    """
    sk, n_frames = h.skeleton, h.n_frames
    n_channels = sum(len(c) for c in sk.channels)
    capacity = min(n_frames, block.size() // max(1, 2 * n_channels) + 1)
    rotations = np.empty((capacity, sk.n_joints, 4))
    translations = np.empty((capacity, sk.n_joints, 3))
    stream = block.stream()
    got = 0  # frame lines read (including any beyond the declared count)
    while got < n_frames + 2:  # two beyond are enough to tell "too many"
        want = min(_READ_ROWS, n_frames + 2 - got)
        values = _load_values(stream, want, n_channels)
        if values is None:
            return _read_frames_slow(block, path, h)
        k = values.shape[0]
        use = min(k, n_frames - got, capacity - got)
        if use > 0:
            _convert_into(sk, values[:use], rotations[got:got + use], translations[got:got + use])
        got += k
        if k < want:
            break
    if got < n_frames:
        data = block.data()
        end_line = h.start_line + len(_NEWLINE.findall(data.decode("latin-1"))) + 1
        raise BvhError(f"{path}, line {end_line}: declares {n_frames} frames but the file ends "
                       f"after {got} frame lines")
    if got > n_frames + 1:
        line = _frame_line_number(block.data(), h.start_line, n_frames + 1)
        raise BvhError(f"{path}, line {line}: declares {n_frames} frames but has more than "
                       f"{n_frames + 1} frame lines (one extra is tolerated)")
    return rotations, translations


def _read_frames_slow(block, path: str, h: _Header) -> tuple[np.ndarray, np.ndarray]:
    """numpy's reader failed: CR line ends (it splits at "\n" only), or a bad line to name."""
    data = block.data()
    if b"\r" in data:  # again, with "\n" line ends (the line numbers stay the same)
        return _read_frames(_MemoryBlock(data.replace(b"\r\n", b"\n").replace(b"\r", b"\n"), 0),
                            path, h)
    _locate_bad_line(data, path, h.start_line, sum(len(c) for c in h.skeleton.channels))


def _load_values(stream, max_rows: int, n_channels: int) -> np.ndarray | None:
    """Up to ``max_rows`` rows of ``n_channels`` finite values, or None when the rows are not that."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data"
            values = np.loadtxt(stream, dtype=np.float64, ndmin=2, comments=None,
                                encoding="latin-1", quotechar=None, max_rows=max_rows)
    except ValueError:
        return None
    if values.shape[0] == 0:
        return np.zeros((0, n_channels))
    if values.shape[1] != n_channels or not np.isfinite(values).all():
        return None
    return values


def _block_lines(data: bytes) -> list[str]:
    return _NEWLINE.split(data.decode("utf-8", errors="replace"))


def _frame_line_number(data: bytes, start_line: int, k: int) -> int:
    """Line number of the frame line with 0-based index ``k`` (blank lines skipped)."""
    seen = 0
    for n, line in enumerate(_block_lines(data)):
        if line.split():
            if seen == k:
                return start_line + n + 1
            seen += 1
    return start_line


def _locate_bad_line(data: bytes, path: str, start_line: int, n_channels: int) -> None:
    for k, line in enumerate(_block_lines(data)):
        toks = [t for t in _FIELD_SEP.split(line) if t]
        if not toks:
            continue
        where = f"{path}, line {start_line + k + 1}"
        bad = next((t for t in toks if not _NUMBER.match(t)), None)
        if bad is not None:
            if _is_nonfinite(bad):
                raise BvhError(f"{where}: NaN or infinite value {bad[:20]!r} in frame data")
            raise BvhError(f"{where}: not a number: {bad[:40]!r}")
        if len(toks) != n_channels:
            raise BvhError(f"{where}: frame line has {len(toks)} values, the channels declare "
                           f"{n_channels}")
        if not np.isfinite([float(t) for t in toks]).all():
            raise BvhError(f"{where}: number out of range (overflows to infinity) in frame data")
    raise BvhError(f"{path}, line {start_line + 1}: frame data could not be read")


def _is_nonfinite(t: str) -> bool:
    try:
        return not np.isfinite(float(t))
    except ValueError:
        return False


def _dominant_newline(text: str) -> str:
    crlf = text.count("\r\n")
    lf = text.count("\n") - crlf
    cr = text.count("\r") - crlf
    return max((crlf, "\r\n"), (lf, "\n"), (cr, "\r"))[1]


# ------------------------------------------------------------------------------ channels <-> pose


@functools.lru_cache(maxsize=256)
def _layout(channels: tuple[tuple[str, ...], ...]):
    """Column bookkeeping of a channel layout, shared by every file with that layout.

    Returns ``(n_channels, groups, pos_dst, pos_src)``: ``groups`` lists, per rotation order, the
    joints ``(n,)`` with that order and their angle columns ``(n, 3)`` in order; position channel
    ``pos_src[m]`` goes to element ``pos_dst[m]`` of the flattened ``(J * 3)`` translations.
    """
    by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
    pos_dst, pos_src = [], []
    col = 0
    for j, chans in enumerate(channels):
        cols = {c: col + i for i, c in enumerate(chans)}
        col += len(chans)
        for axis, c in enumerate(POSITION_CHANNELS):
            if c in cols:
                pos_dst.append(3 * j + axis)
                pos_src.append(cols[c])
        order = "".join(c[0] for c in chans if c in ROTATION_CHANNELS)
        if order:
            joints, angle_cols = by_order.setdefault(order, ([], []))
            joints.append(j)
            angle_cols.append([cols[a + "rotation"] for a in order])
    groups = tuple((order, np.array(js, dtype=np.intp), np.array(cs, dtype=np.intp).reshape(-1, 3))
                   for order, (js, cs) in by_order.items())
    return col, groups, np.array(pos_dst, dtype=np.intp), np.array(pos_src, dtype=np.intp)


def channels_to_pose(skeleton: Skeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Channel values ``(T, C)`` (degrees, file units) -> rotations ``(T, J, 4)``, translations ``(T, J, 3)``."""
    values = np.asarray(values, dtype=np.float64)
    t, j = values.shape[0], skeleton.n_joints
    rotations, translations = np.empty((t, j, 4)), np.empty((t, j, 3))
    _convert_into(skeleton, values, rotations, translations)
    return rotations, translations


def _convert_into(skeleton: Skeleton, values: np.ndarray, rotations: np.ndarray,
                  translations: np.ndarray) -> None:
    n_channels, groups, pos_dst, pos_src = _layout(tuple(skeleton.channels))
    t, j = values.shape[0], skeleton.n_joints
    if values.ndim != 2 or values.shape[1] != n_channels:
        raise ValueError(f"values have shape {values.shape}, the channels need (T, {n_channels})")
    if sum(len(g[1]) for g in groups) < j:
        rotations[:] = (1.0, 0.0, 0.0, 0.0)
    translations[:] = skeleton.offsets
    if len(pos_dst):
        translations.reshape(t, j * 3)[:, pos_dst] = values[:, pos_src]
    for start in range(0, t, _CONVERT_ROWS):
        stop = min(start + _CONVERT_ROWS, t)
        piece = values[start:stop]
        for order, joints, cols in groups:
            g = len(joints)
            # tangents of the quarter angles, angle-major: (n, 3, g)
            tq = np.take(piece, cols.T.ravel(), axis=1)
            tq *= _QUARTER_DEG
            np.tan(tq, out=tq)
            c, s = rot._cos_sin_of_tan(tq)
            c, s = c.reshape(-1, 3, g), s.reshape(-1, 3, g)
            if g == j:
                rot._half_cs_to_quat(c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2], order,
                                     out=rotations[start:stop])
            else:
                rotations[start:stop, joints] = rot._half_cs_to_quat(
                    c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2], order)


def pose_to_channels(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Inverse of ``channels_to_pose``: channel values ``(T, C)``, Euler angles continuous in time."""
    pieces = list(_channel_pieces(skeleton, rotations, translations, _CONVERT_ROWS))
    if len(pieces) == 1:
        return pieces[0][1]
    return np.concatenate([p for _, p in pieces]) if pieces else \
        np.empty((0, _layout(tuple(skeleton.channels))[0]))


def _channel_pieces(skeleton: Skeleton, rotations, translations, rows: int):
    """``(start, values)`` for consecutive pieces of ``rows`` frames; continuous across pieces."""
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    n_channels, groups, pos_dst, pos_src = _layout(tuple(skeleton.channels))
    t, j = rotations.shape[0], skeleton.n_joints
    if rotations.shape != (t, j, 4) or translations.shape != (t, j, 3):
        raise ValueError(f"rotations {rotations.shape} and translations {translations.shape} do not "
                         f"fit {t} frames of {j} joints")
    previous: dict[str, np.ndarray] = {}
    for start in range(0, t, rows):
        stop = min(start + rows, t)
        out = np.empty((stop - start, n_channels))
        if len(pos_dst):
            out[:, pos_src] = translations[start:stop].reshape(stop - start, j * 3)[:, pos_dst]
        for order, joints, cols in groups:
            q = rotations[start:stop] if len(joints) == j else rotations[start:stop, joints]
            euler = rot.continuous_euler(rot.quat_to_euler(q, order), axis=0,
                                         previous=previous.get(order))
            previous[order] = euler[-1].copy()
            euler *= 180.0 / np.pi
            out[:, cols] = euler
        yield start, out


# ---------------------------------------------------------------------------------------- writing


def format_bvh(motion: Motion) -> str:
    """The BVH text of ``motion``, with its source file's header when it has one."""
    return b"".join(_bvh_pieces(motion)).decode("utf-8")


def write_bvh(path: str | os.PathLike, motion: Motion) -> None:
    """Write ``motion`` to ``path`` atomically: the file appears whole or not at all.

    The text goes to a temporary file beside ``path`` that is renamed over it when complete; any
    failure (bad values, a full disk, an interrupt) removes the temporary file and leaves an
    existing ``path`` untouched.
    """
    _atomic_write(path, _bvh_pieces(motion))


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path`` and rename it into place."""
    _atomic_write(path, iter([text.encode("utf-8")]))


def _atomic_write(path: str | os.PathLike, pieces) -> None:
    first = next(pieces)  # the header: what can be refused up front is refused before a file exists
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(first)
        for piece in pieces:
            f.write(piece)




def _bvh_pieces(motion: Motion):
    """Generator of the file's bytes, header first; the checks that can be made up front are made
    before it is returned, so that a refused motion never creates a file."""
    label = _source_path(motion) or "motion"
    if not (np.isfinite(motion.rotations).all() and np.isfinite(motion.translations).all()):
        raise BvhError(f"{label}: refusing to write NaN or infinite values")
    if not (math.isfinite(motion.frame_time) and motion.frame_time > 0):
        raise BvhError(f"{label}: frame time {motion.frame_time!r} is not a positive number of seconds")
    src = motion.source if isinstance(motion.source, BvhSource) else None
    nl = src.newline if src else "\n"
    if src is not None and src.skeleton is not None and not _same_skeleton(src.skeleton, motion.skeleton):
        src = None  # the header no longer describes the skeleton: write a fresh one
    header = src.header if src else _hierarchy_text(motion.skeleton, nl) + "MOTION" + nl
    try:
        same_ft = src is not None and abs(float(src.frame_time_text) - motion.frame_time) < 1e-12
    except ValueError:
        same_ft = False
    ft = src.frame_time_text if same_ft else repr(float(motion.frame_time))
    pieces = _channel_pieces(motion.skeleton, motion.rotations, motion.translations, _FORMAT_ROWS)
    return _pieces(header + f"Frames: {motion.n_frames}{nl}Frame Time: {ft}{nl}", pieces, nl, label)


def _pieces(head: str, pieces, nl: str, label: str):
    yield head.encode("utf-8")
    nl_b = nl.encode("ascii")
    for _, values in pieces:
        if not np.isfinite(values).all():  # e.g. quaternions so large that their squares overflow
            raise BvhError(f"{label}: refusing to write NaN or infinite values")
        yield _format_piece(values, nl, nl_b)


def _source_path(motion: Motion) -> str:
    return motion.source.path if isinstance(motion.source, BvhSource) else ""


def _same_skeleton(a: Skeleton, b: Skeleton) -> bool:
    return (a is b) or (a.names == b.names and tuple(a.channels) == tuple(b.channels)
                        and np.array_equal(a.parents, b.parents)
                        and np.array_equal(a.offsets, b.offsets))


def _format_rows(values: np.ndarray, nl: str):
    """Yield the motion block as bytes, every value as ``'%.6f'`` would write it."""
    if values.size == 0:
        return
    nl_b = nl.encode("ascii")
    for start in range(0, values.shape[0], _FORMAT_ROWS):
        yield _format_piece(values[start:start + _FORMAT_ROWS], nl, nl_b)


def _format_piece(values: np.ndarray, nl: str, nl_b: bytes) -> bytes:
    out = format_fixed6(values, nl_b)
    return out if out is not None else _format_rows_slow(values, nl).encode("ascii")


def _format_rows_slow(values: np.ndarray, nl: str) -> str:
    row = " ".join(["%.6f"] * values.shape[1]) + nl
    return (row * values.shape[0]) % tuple(values.ravel().tolist())


def _word_table(texts: list[bytes], width: int, dtype) -> np.ndarray:
    """Each text right-aligned in ``width`` bytes (0 bytes on the left, deleted later), as words."""
    raw = b"".join(t.rjust(width, b"\0") for t in texts)
    return np.frombuffer(raw, dtype=np.dtype(dtype).newbyteorder("<")).astype(dtype)


# integer part < 1000 with its sign: [0.., '-'?, digits]; index ip + 1000 * negative
_INT3 = _word_table([b"%d" % i for i in range(1000)] + [b"-%d" % i for i in range(1000)], 4, np.uint32)
# '.', then the first three decimals; the last three decimals, then the separator
_FRAC_HI = _word_table([b".%03d" % i for i in range(1000)], 4, np.uint32)
_FRAC_LO_SP = _word_table([b"%03d " % i for i in range(1000)], 4, np.uint32)
_NL_XOR = np.uint32((0x20 ^ 0x0A) << 24)  # turns the last value's ' ' into '\n'
# integer part >= 1000: its part above the last three digits, with the sign; and those three
_INT_HI = _word_table([b"%d" % i for i in range(10000)] + [b"-%d" % i for i in range(10000)], 8,
                      np.uint64)
_INT_LO3 = _word_table([b"%03d" % i for i in range(1000)], 4, np.uint32)


def format_fixed6(values: np.ndarray, newline: bytes = b"\n") -> bytes | None:
    """Rows of ``values (T, C)`` as text, each value exactly as ``'%.6f' % v`` writes it.

    Values are separated by one space and each row ends with ``newline``. Vectorised: ``|v| * 1e6``
    is rounded to an integer, whose digits (with the sign) are looked up three at a time as whole
    machine words, one fixed-width slot per value; the unused leading bytes of the slots are
    then deleted. Returns None (the caller then uses ``%``) where that could differ from
    ``'%.6f'``: a scaled value within rounding error of a half (where the exact binary value
    decides the rounding), ``|v| >= 1e7``, or a non-finite value. The sign is that of ``'%.6f'``:
    ``-0.0`` and negatives that round to zero give ``-0.000000``.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        return None
    if v.size == 0:
        return newline * v.shape[0]
    scaled = np.abs(v)
    scaled *= 1e6
    top = scaled.max()
    if not top < 9999999999999.5:  # the integer part must round below 10**7; also catches NaN
        return None
    rounded = np.rint(scaled)
    tol = top * 2.0 ** -52  # |exact product - scaled| <= ulp / 2 <= this
    if np.abs(scaled - rounded).max() >= 0.5 - tol:
        # some value may sit on a rounding tie: decide per value, give up where undecidable
        if (np.abs(scaled - np.floor(scaled) - 0.5) <= scaled * 2.0 ** -52).any():
            return None
    r = rounded.astype(np.int64)
    ip = r // 1000000
    fp = r - ip * 1000000
    fh = fp // 1000
    fl = fp - fh * 1000
    neg = np.signbit(v)
    n, c = v.shape
    if top < 999999999.5:  # every integer part < 1000: 12-byte slots
        slots = np.empty((n, c, 3), np.uint32)
        ip += neg * 1000
        _INT3.take(ip, out=slots[..., 0])
    else:  # < 10**7: 20-byte slots [high part with sign | last 3 integer digits | ...]
        slots = np.empty((n, c, 5), np.uint32)
        hi = ip // 1000
        lo = ip - hi * 1000
        small = hi == 0
        wide = slots[..., :2].view(np.uint64)[..., 0]
        np.copyto(wide, _INT_HI.take(hi + neg * 10000))
        wide[small] = 0
        np.copyto(slots[..., 2], np.where(small, _INT3.take(lo + neg * 1000), _INT_LO3.take(lo)))
    _FRAC_HI.take(fh, out=slots[..., -2])
    _FRAC_LO_SP.take(fl, out=slots[..., -1])
    slots[:, -1, -1] ^= _NL_XOR
    if not np.little_endian:
        slots = slots.byteswap()
    text = slots.tobytes().translate(None, b"\0")
    if newline != b"\n":
        text = text.replace(b"\n", newline)
    return text


def _hierarchy_text(skeleton: Skeleton, nl: str = "\n") -> str:
    """A fresh hierarchy for a skeleton without a matching source file (zero-length End Sites)."""
    children = {j: [k for k, p in enumerate(skeleton.parents) if p == j] for j in range(skeleton.n_joints)}
    out = ["HIERARCHY" + nl]

    def num(x) -> str:
        return repr(float(x))

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        kind = "ROOT" if skeleton.parents[j] < 0 else "JOINT"
        out.append(f"{ind}{kind} {skeleton.names[j]}{nl}{ind}{{{nl}")
        o = skeleton.offsets[j]
        out.append(f"{ind}\tOFFSET {num(o[0])} {num(o[1])} {num(o[2])}{nl}")
        chans = skeleton.channels[j]
        out.append(f"{ind}\tCHANNELS {len(chans)}{''.join(' ' + c for c in chans)}{nl}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            out.append(f"{ind}\tEnd Site{nl}{ind}\t{{{nl}{ind}\t\tOFFSET 0.0 0.0 0.0{nl}{ind}\t}}{nl}")
        out.append(f"{ind}}}{nl}")

    emit(0, 0)
    return "".join(out)
