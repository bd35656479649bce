"""Reading BVH: the hierarchy parser and the fast frame reader (see the package docstring)."""
from __future__ import annotations

import io
import math
import os
import re
import warnings
from dataclasses import dataclass

import numpy as np

from ..motion import POSITION_CHANNELS, ROTATION_CHANNELS, Motion, Skeleton

from .channels import _convert_into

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
_READ_ROWS = 4096  # frame lines per piece handed to numpy's reader
_HEAD_BYTES = 1 << 20  # files up to this size are read whole; beyond, the frames stream from disk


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
