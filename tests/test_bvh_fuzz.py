"""Fuzzing msxfer.bvh with mutated real files: every outcome is a consistent Motion or a BvhError,
within a time bound, never another exception and never a hang."""
from __future__ import annotations

import os
import re
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvh_fixtures import time_bound
from msxfer import bvh
from msxfer.bvh import BvhError, format_bvh, parse_bvh, read_bvh

# small real files from wild/: 2 joints with a joint named 'End'; bvhio's own example; a root with
# rotation channels only; a root listing rotations before positions
SEEDS = ["bvh_anim_simple.bvh", "bvhio_example.bvh", "derived_root3ch_rotonly.bvh",
         "pybvh_rotation_first_root.bvh"]
PER_EXAMPLE_S = 2.0

TOKENS = [b"nan", b"NaN", b"inf", b"-inf", b"1e999", b"-", b".", b"1.2.3", b"abc", b"{", b"}",
          b"ROOT", b"JOINT", b"End", b"Site", b"OFFSET", b"CHANNELS", b"3", b"6", b"0", b"-1",
          b"Xscale", b"Xposition", b"zROTATION", b"MOTION", b"HIERARCHY", b"Frames:", b"Frame",
          b"Time:", b"\x00", b"\xff", b"\xc3\xa9", b"\xef\xbb\xbf", b"\t", b"\r", b"\r\n", b"\n\n",
          b"1e-300", b"+5", b"99999999999999999999"]
NUMBER = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


@pytest.fixture(scope="module")
def seeds(wild_dir):
    return [(wild_dir / name).read_bytes() for name in SEEDS]


def _split(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True) or [b""]


@st.composite
def mutation(draw, data: bytes) -> bytes:
    lines = _split(data)
    kind = draw(st.sampled_from([
        "delete_line", "duplicate_line", "swap_lines", "truncate", "insert_token", "flip_byte",
        "number_to_nan", "replace_number", "insert_bytes", "line_ending", "drop_token",
        "duplicate_block"]))
    i = draw(st.integers(0, len(lines) - 1))
    j = draw(st.integers(0, len(lines) - 1))
    if kind == "delete_line":
        del lines[i]
    elif kind == "duplicate_line":
        lines.insert(i, lines[i])
    elif kind == "swap_lines":
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "truncate":
        return data[:draw(st.integers(0, max(0, len(data) - 1)))]
    elif kind == "insert_token":
        tok = draw(st.sampled_from(TOKENS))
        words = lines[i].split(b" ")
        k = draw(st.integers(0, len(words)))
        lines[i] = b" ".join(words[:k] + [tok] + words[k:])
    elif kind == "flip_byte":
        if not data:
            return data
        k = draw(st.integers(0, len(data) - 1))
        return data[:k] + bytes([data[k] ^ draw(st.integers(1, 255))]) + data[k + 1:]
    elif kind in ("number_to_nan", "replace_number"):
        numbers = list(NUMBER.finditer(data))
        if not numbers:
            return data
        m = numbers[draw(st.integers(0, len(numbers) - 1))]
        new = b"nan" if kind == "number_to_nan" else draw(st.sampled_from(
            [b"inf", b"-nan", b"1e400", b"", b"x", b"0x10", b"1,5", b"--1", b"3.14159265358979"]))
        return data[:m.start()] + new + data[m.end():]
    elif kind == "insert_bytes":
        k = draw(st.integers(0, len(data)))
        return data[:k] + draw(st.binary(min_size=1, max_size=8)) + data[k:]
    elif kind == "line_ending":
        lines[i] = lines[i].rstrip(b"\r\n") + draw(st.sampled_from([b"\r", b"\r\n", b"\n", b""]))
    elif kind == "drop_token":
        words = lines[i].split()
        if words:
            del words[draw(st.integers(0, len(words) - 1))]
            lines[i] = b" ".join(words) + b"\n"
    elif kind == "duplicate_block":
        lines = lines[:i] + lines[i:j + 1] + lines[i:]
    return b"".join(lines)


@st.composite
def mutated(draw):
    which = draw(st.integers(0, len(SEEDS) - 1))
    n = draw(st.integers(1, 3))
    return which, n, draw(st.data())


def _check_consistent(m, data: bytes) -> None:
    sk = m.skeleton
    t, j = m.n_frames, sk.n_joints
    assert len(sk.names) == j == len(sk.channels) == sk.offsets.shape[0] == len(sk.parents)
    assert sk.parents[0] == -1 and all(0 <= p < k for k, p in enumerate(sk.parents[1:], 1))
    assert np.isfinite(sk.offsets).all()
    assert m.rotations.shape == (t, j, 4) and m.translations.shape == (t, j, 3)
    assert np.isfinite(m.rotations).all() and np.isfinite(m.translations).all()
    assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-9)
    assert np.isfinite(m.frame_time) and m.frame_time > 0
    if data.count(b"Frames:") == 1:
        declared = int(re.search(rb"Frames:\s*(\S+)", data).group(1))
        assert t == declared
    # whatever was read can be written and read back to the same thing
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.names == sk.names and back.skeleton.channels == sk.channels
    assert back.n_frames == t
    if t:
        d = np.minimum(np.abs(back.rotations - m.rotations).max(-1),
                       np.abs(back.rotations + m.rotations).max(-1))
        assert d.max() < 1e-6
        assert np.abs(back.translations - m.translations).max() < 1e-5 + 1e-6 * np.abs(m.translations).max()


def _outcome(data: bytes, via_file: bool) -> str:
    if not via_file:
        try:
            m = parse_bvh(data, "fuzz.bvh")
        except BvhError as e:
            assert "fuzz.bvh" in str(e)
            return "error"
        _check_consistent(m, data)
        return "ok"
    fd, path = tempfile.mkstemp(suffix=".bvh")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        try:
            m = read_bvh(path)
        except BvhError as e:
            assert path in str(e)
            return "error"
        _check_consistent(m, data)
        return "ok"
    finally:
        os.unlink(path)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(mutated(), st.sampled_from(["memory", "file", "stream"]))
def test_mutated_files_read_or_raise_bvh_error(seeds, case, how):
    which, n, data_strategy = case
    data = seeds[which]
    for _ in range(n):
        data = data_strategy.draw(mutation(data))
    head = bvh._HEAD_BYTES
    if how == "stream":  # force the large-file path (header from the first bytes, frames streamed)
        bvh._HEAD_BYTES = 64
    try:
        with time_bound(PER_EXAMPLE_S):
            _outcome(data, via_file=how != "memory")
    finally:
        bvh._HEAD_BYTES = head


def test_unmutated_seeds_read(seeds):
    for data in seeds:
        for via_file in (False, True):
            assert _outcome(data, via_file) == "ok"
