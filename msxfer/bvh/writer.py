"""Writing BVH: the source header kept verbatim, a vectorised %.6f formatter, atomic output."""
from __future__ import annotations

import math
import os

import numpy as np

from ..fileio import atomic_path
from ..motion import Motion, Skeleton

from .channels import _channel_pieces
from .reader import BvhError, BvhSource

def format_bvh(motion: Motion) -> str:
    """The BVH text of ``motion``, with its source file's header when it has one."""
    return b"".join(_bvh_pieces(motion)).decode("utf-8")

_FORMAT_ROWS = 1024  # frames per piece when formatting text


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

