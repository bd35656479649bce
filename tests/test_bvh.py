"""msxfer.bvh: every shared file reads and round-trips; synthetic files with known angles; bad input
raises BvhError naming file and line; the writer (channel order, gimbal lock, continuity, no NaN,
atomic, '%.6f' text)."""
from __future__ import annotations

import os
import re
import stat

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvh_fixtures import (J, ORDERS, POS, bvh_text, euler_matrix, fk_positions, mixed_skeleton,
                          quat_matrix, rot_channels, write)
from msxfer import fileio  # noqa: E402
from msxfer import bvh
from msxfer.bvh import channels as bvh_channels
from msxfer.bvh import writer as bvh_writer
from msxfer import rotations as rot
from msxfer.bvh import BvhError, format_bvh, parse_bvh, read_bvh, write_bvh
from msxfer.motion import Motion, Skeleton, world_positions

BROKEN = "broken_head_double_offset.bvh"


# ----------------------------------------------------------------------------- shared data


def _manifest(folder) -> dict[str, dict[str, str]]:
    rows = [line.split("\t") for line in (folder / "MANIFEST.tsv").read_text().splitlines()]
    head = rows[0]
    return {r[0]: dict(zip(head, r)) for r in rows[1:] if r and r[0]}


def _check_motion(m: Motion) -> None:
    sk = m.skeleton
    t, j = m.n_frames, sk.n_joints
    assert m.rotations.shape == (t, j, 4) and m.translations.shape == (t, j, 3)
    assert m.rotations.dtype == np.float64 and m.translations.dtype == np.float64
    assert np.isfinite(m.rotations).all() and np.isfinite(m.translations).all()
    assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-12)
    assert sk.parents[0] == -1 and all(0 <= p < k for k, p in enumerate(sk.parents[1:], 1))
    assert sk.offsets.shape == (j, 3) and len(sk.channels) == j
    assert m.frame_time > 0


def _read_folder(folder, manifest_frames: bool):
    manifest = _manifest(folder) if manifest_frames else {}
    files = sorted(folder.glob("*.bvh"))
    for f in files:
        m = read_bvh(f)
        _check_motion(m)
        if f.name in manifest:
            assert m.n_frames == int(manifest[f.name]["frames"]), f.name
            assert abs(m.frame_time - float(manifest[f.name]["frame_time"])) < 1e-6, f.name
    return files


def test_every_xia_file_reads(xia_dir):
    assert len(_read_folder(xia_dir, True)) == 572


def test_every_bandai_file_reads(bandai_dir):
    assert len(_read_folder(bandai_dir, True)) == 174


def test_every_wild_file_reads_but_the_broken_one(wild_dir):
    files = sorted(wild_dir.glob("*.bvh"))
    assert len(files) == 37
    for f in files:
        if f.name == BROKEN:
            with pytest.raises(BvhError) as e:
                read_bvh(f)
            msg = str(e.value)
            assert str(f) in msg and re.search(r"line \d+", msg), msg
            assert "second OFFSET" in msg
        else:
            _check_motion(read_bvh(f))


def _original_frame_time_text(raw: bytes) -> str:
    return re.search(rb"Frame Time:[ \t]*(\S+)", raw).group(1).decode()


def _round_trip_folder(folder, tmp_path) -> int:
    out = tmp_path / "round_trip.bvh"
    n = 0
    batch: dict[tuple, list] = {}  # world positions compared in batches of one skeleton (fast)

    def flush(key):
        pairs = batch.pop(key)
        sk = pairs[0][0].skeleton
        a = Motion(sk, np.concatenate([p[0].rotations for p in pairs]),
                   np.concatenate([p[0].translations for p in pairs]), 1.0)
        b = Motion(sk, np.concatenate([p[1].rotations for p in pairs]),
                   np.concatenate([p[1].translations for p in pairs]), 1.0)
        err = np.abs(world_positions(a) - world_positions(b)).max(axis=(1, 2))
        worst = int(np.argmax(err))
        owner = np.repeat([p[2] for p in pairs], [p[0].n_frames for p in pairs])[worst]
        assert err[worst] < 1e-4, (owner, err[worst])

    for f in sorted(folder.glob("*.bvh")):
        if f.name == BROKEN:
            continue
        m = read_bvh(f)
        write_bvh(out, m)
        written = out.read_bytes()
        m2 = read_bvh(out)
        a, b = m.skeleton, m2.skeleton
        assert a.names == b.names and a.channels == b.channels, f.name
        assert np.array_equal(a.parents, b.parents) and np.array_equal(a.offsets, b.offsets), f.name
        assert m2.n_frames == m.n_frames and m2.frame_time == m.frame_time, f.name
        if m.n_frames:
            key = (a.names, a.channels, a.parents.tobytes(), a.offsets.tobytes())
            batch.setdefault(key, []).append((m, m2, f.name))
            if sum(p[0].n_frames for p in batch[key]) > 20000:
                flush(key)
        # the header comes back byte for byte (after a BOM, which is not written back)
        raw = f.read_bytes()
        raw = raw[3:] if raw.startswith(b"\xef\xbb\xbf") else raw
        header = m.source.header.encode("utf-8")
        assert raw.startswith(header) and written.startswith(header), f.name
        assert header.rstrip().endswith(b"MOTION"), f.name
        assert _original_frame_time_text(written) == _original_frame_time_text(raw), f.name
        assert b"nan" not in written.lower() and b"inf" not in written.lower(), f.name
        n += 1
    for key in list(batch):
        flush(key)
    return n


def test_xia_round_trip(xia_dir, tmp_path):
    assert _round_trip_folder(xia_dir, tmp_path) == 572


def test_bandai_round_trip(bandai_dir, tmp_path):
    assert _round_trip_folder(bandai_dir, tmp_path) == 174


def test_wild_round_trip(wild_dir, tmp_path):
    assert _round_trip_folder(wild_dir, tmp_path) == 36


def test_wild_specials(wild_dir):
    """What MANIFEST.tsv says is special about some wild files is what we read."""
    m = read_bvh(wild_dir / "pybvh_rotation_first_root.bvh")
    assert m.skeleton.channels[0] == rot_channels("ZXY") + POS
    m = read_bvh(wild_dir / "derived_root3ch_rotonly.bvh")
    assert all(c.endswith("rotation") for c in m.skeleton.channels[0])
    assert np.array_equal(m.translations[:, 0], np.broadcast_to(m.skeleton.offsets[0], (m.n_frames, 3)))
    assert read_bvh(wild_dir / "derived_zero_frames.bvh").n_frames == 0
    assert read_bvh(wild_dir / "dme_rest.bvh").n_frames == 1
    bom = read_bvh(wild_dir / "derived_bom_crlf.bvh")
    plain = read_bvh(wild_dir / "bvh_anim_simple.bvh")
    assert bom.skeleton.names == plain.skeleton.names == ("Base", "End")
    assert np.array_equal(bom.rotations, plain.rotations)
    assert bom.source.newline == "\r\n"
    zp = read_bvh(wild_dir / "derived_ZPosition_case.bvh")
    assert zp.skeleton.channels[0][2] == "Zposition"
    assert np.array_equal(zp.translations, plain.translations)
    cmu = read_bvh(wild_dir / "cmu_12_01_walk.bvh")
    assert cmu.source.frame_time_text == ".0083333" and cmu.frame_time == 0.0083333
    assert any(":" in n for n in read_bvh(wild_dir / "mixamo_freebvh.bvh").skeleton.names)
    sk = read_bvh(wild_dir / "pybvh_example_mixed_orders.bvh").skeleton
    assert {sk.rotation_order(k) for k in range(sk.n_joints)} == {"XZY", "YZX", "ZYX", "XYZ"}


# ------------------------------------------------------------------ synthetic files, known angles


def _frames_for(joints: list[J], n: int, seed: int = 0):
    """Rows of channel values (6-decimal numbers) plus the per-joint angles and positions."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n):
        row = []
        for j in joints:
            for c in j.channels:
                if c.lower().endswith("position"):
                    row.append(round(float(rng.uniform(-50, 50)), 6))
                else:
                    row.append(round(float(rng.uniform(-179, 179)), 6))
        rows.append(row)
    return rows


def _expected(joints: list[J], rows):
    """Independent expectations: local matrices, translations and world positions per frame."""
    mats, trans, worlds = [], [], []
    parents = [j.parent for j in joints]
    offsets = [j.offset for j in joints]
    for row in rows:
        col = 0
        frame_m, frame_t = [], []
        for j in joints:
            vals = {c.lower(): float(row[col + i]) for i, c in enumerate(j.channels)}
            col += len(j.channels)
            order = "".join(c[0].upper() for c in j.channels if c.lower().endswith("rotation"))
            frame_m.append(euler_matrix(order, [vals[a.lower() + "rotation"] for a in order])
                           if order else np.eye(3))
            frame_t.append([vals.get(a + "position", o) for a, o in zip("xyz", j.offset)])
        mats.append(frame_m)
        trans.append(frame_t)
        worlds.append(fk_positions(parents, offsets, frame_m, frame_t))
    return np.array(mats), np.array(trans), np.array(worlds)


def _assert_matches(m: Motion, joints: list[J], rows, tol=1e-12):
    mats, trans, worlds = _expected(joints, rows)
    assert m.n_frames == len(rows)
    assert m.skeleton.names == tuple(j.name for j in joints)
    assert list(m.skeleton.parents) == [j.parent for j in joints]
    assert np.array_equal(m.skeleton.offsets, np.array([j.offset for j in joints], dtype=float))
    if rows:
        got = np.array([[quat_matrix(q) for q in frame] for frame in m.rotations])
        assert np.abs(got - mats).max() < tol
        assert np.abs(m.translations - trans).max() < tol
        assert np.abs(world_positions(m) - worlds).max() < 1e-9


def _mixed_line_ends(text: str) -> str:
    lines = text.split("\n")
    ends = ["\r\n", "\n", "\r\n", "\n", "\n"]
    return "".join(line + ends[k % len(ends)] for k, line in enumerate(lines[:-1])) + lines[-1]


@pytest.mark.parametrize("variant", [
    "plain", "crlf", "cr", "mixed_eol", "spaces_indent", "tabs_between_values",
    "multiple_spaces", "bom", "scientific", "brace_on_joint_line", "miscased_channels"])
def test_mixed_orders_known_angles(variant, tmp_path):
    joints = mixed_skeleton()
    rows = _frames_for(joints, 7)
    kw = {}
    if variant == "spaces_indent":
        kw["indent"] = "    "
    if variant == "scientific":
        kw["number"] = lambda x: f"{x:.15e}"
    if variant == "brace_on_joint_line":
        joints = [J(j.name, j.parent, j.offset, j.channels, brace_on_line=True) for j in joints]
    if variant == "miscased_channels":
        weird = {"Xposition": "XPOSITION", "Yposition": "yposition", "Zposition": "ZPosition",
                 "Xrotation": "xRotation", "Yrotation": "YROTATION", "Zrotation": "Zrotation"}
        written = [J(j.name, j.parent, j.offset, tuple(weird[c] for c in j.channels)) for j in joints]
    else:
        written = joints
    text = bvh_text(written, rows, frame_time=".0083333", **kw)
    if variant == "crlf":
        text = text.replace("\n", "\r\n")
    elif variant == "cr":
        text = text.replace("\n", "\r")
    elif variant == "mixed_eol":
        text = _mixed_line_ends(text)
    elif variant == "tabs_between_values":
        head, motion = text.split("Frame Time: .0083333\n")
        text = head + "Frame Time: .0083333\n" + motion.replace(" ", "\t")
    elif variant == "multiple_spaces":
        text = text.replace(" ", "   ")
    data = text.encode()
    if variant == "bom":
        data = b"\xef\xbb\xbf" + data
    m = read_bvh(write(tmp_path / f"{variant}.bvh", data))
    _assert_matches(m, joints, rows)
    assert m.skeleton.channels[0] == POS + rot_channels("ZXY")
    assert {m.skeleton.rotation_order(k) for k in range(6)} == set(ORDERS)
    assert m.frame_time == 0.0083333 and m.source.frame_time_text == ".0083333"
    # the same bytes parsed from memory give the same motion
    m2 = parse_bvh(data, "mem.bvh")
    assert np.array_equal(m2.rotations, m.rotations) and np.array_equal(m2.translations, m.translations)


@pytest.mark.parametrize("n_frames", [0, 1, 2, 500])
def test_frame_counts(n_frames, tmp_path):
    joints = mixed_skeleton()
    rows = _frames_for(joints, n_frames, seed=n_frames)
    m = read_bvh(write(tmp_path / "n.bvh", bvh_text(joints, rows)))
    _assert_matches(m, joints, rows)
    assert m.rotations.shape == (n_frames, 7, 4)
    m2 = parse_bvh(format_bvh(m))
    assert m2.n_frames == n_frames


def test_root_rotations_before_positions_and_rotation_only_root(tmp_path):
    first = [J("Root", -1, (3.0, 4.0, 5.0), rot_channels("YXZ") + POS),
             J("Child", 0, (0.0, 1.0, 0.0), rot_channels("ZYX"))]
    rows = _frames_for(first, 4, seed=1)
    m = read_bvh(write(tmp_path / "a.bvh", bvh_text(first, rows)))
    _assert_matches(m, first, rows)
    assert np.array_equal(m.translations[:, 0], np.array(rows)[:, 3:6])
    only_rot = [J("Root", -1, (3.0, 4.0, 5.0), rot_channels("ZXY")),
                J("Child", 0, (0.0, 1.0, 0.0), rot_channels("XYZ"))]
    rows = _frames_for(only_rot, 4, seed=2)
    m = read_bvh(write(tmp_path / "b.bvh", bvh_text(only_rot, rows)))
    _assert_matches(m, only_rot, rows)
    assert np.array_equal(m.translations[:, 0], np.tile([3.0, 4.0, 5.0], (4, 1)))


def test_names_end_sites_and_odd_names(tmp_path):
    joints = [J("mixamorig:Hips", -1, (0.0, 0.0, 0.0), POS + rot_channels("ZXY")),
              J("End", 0, (0.0, 0.0, 15.0), rot_channels("ZXY"), end_site=(0.0, 0.0, 30.0)),
              J("Left Hand", 0, (1.0, 0.0, 0.0), rot_channels("XYZ"), end_site=(0.5, 0.0, 0.0))]
    rows = _frames_for(joints, 3, seed=3)
    m = read_bvh(write(tmp_path / "names.bvh", bvh_text(joints, rows)))
    _assert_matches(m, joints, rows)
    assert m.skeleton.names == ("mixamorig:Hips", "End", "Left Hand")


def test_one_extra_frame_line_is_dropped(tmp_path):
    joints = mixed_skeleton()
    rows = _frames_for(joints, 4, seed=4)
    m = read_bvh(write(tmp_path / "extra.bvh", bvh_text(joints, rows, frames_declared=3)))
    _assert_matches(m, joints, rows[:3])
    assert m.n_frames == 3
    text = format_bvh(m)
    assert "Frames: 3\n" in text and len(_written_rows(text)) == 3


def test_large_file_streams_from_disk(tmp_path):
    """Files over 1 MB take the streaming path; same result as parsing from memory."""
    joints = mixed_skeleton()
    rows = _frames_for(joints, 5000, seed=5)
    text = bvh_text(joints, rows).replace("\n", "\r\n")
    assert len(text) > bvh._HEAD_BYTES
    path = write(tmp_path / "large.bvh", text)
    m = read_bvh(path)
    m_mem = parse_bvh(text, str(path))
    assert np.array_equal(m.rotations, m_mem.rotations)
    assert np.array_equal(m.translations, m_mem.translations)
    assert m.source.header == m_mem.source.header and m.source.newline == "\r\n"
    small = read_bvh(write(tmp_path / "small.bvh", bvh_text(joints, rows[:40])))
    _assert_matches(small, joints, rows[:40])
    assert np.array_equal(m.rotations[:40], small.rotations)
    assert np.array_equal(m.translations[:40], small.translations)


@pytest.mark.parametrize("frames", [30, 5000])  # in memory, and streamed from the file (> 1 MB)
def test_non_ascii_names_and_bom_keep_the_frame_offset(frames, tmp_path):
    joints = [J("Hüfte", -1, (0.0, 1.0, 0.0), POS + rot_channels("ZYX")),
              J("Wirbelsäule:Brust", 0, (0.0, 5.0, 0.0), rot_channels("YXZ"))]
    rows = _frames_for(joints, frames, seed=11)
    data = b"\xef\xbb\xbf" + bvh_text(joints, rows).replace("\n", "\r\n").encode("utf-8")
    m = read_bvh(write(tmp_path / "umlaut.bvh", data))
    if frames == 30:
        _assert_matches(m, joints, rows)
    assert m.skeleton.names == ("Hüfte", "Wirbelsäule:Brust") and m.n_frames == frames
    assert np.array_equal(m.translations[:, 0], np.array(rows)[:, :3])
    assert format_bvh(m).encode("utf-8").startswith(data[3:data.index(b"MOTION") + 8])


def test_hierarchy_cache_returns_private_arrays(tmp_path):
    joints = mixed_skeleton()
    text = bvh_text(joints, _frames_for(joints, 2))
    a = parse_bvh(text)
    a.skeleton.offsets[:] = 99.0
    b = parse_bvh(text)
    assert np.array_equal(b.skeleton.offsets, np.array([j.offset for j in joints], dtype=float))


# -------------------------------------------------------------------------------- bad input

GOOD_JOINTS = [J("Hips", -1, (0.0, 0.0, 0.0), POS + rot_channels("ZXY")),
               J("Chest", 0, (0.0, 5.0, 0.0), rot_channels("ZXY"), end_site=(0.0, 2.0, 0.0))]
GOOD_ROWS = [[0, 1, 2, 10, 20, 30, 1, 2, 3], [1, 2, 3, 11, 21, 31, 2, 3, 4],
             [2, 3, 4, 12, 22, 32, 3, 4, 5]]
GOOD = bvh_text(GOOD_JOINTS, GOOD_ROWS, frame_time="0.01", indent="  ", number=lambda x: f"{x:g}")
# line numbers of GOOD: 1 HIERARCHY, 2 ROOT Hips, 5 CHANNELS 6, 6 JOINT Chest, 9 CHANNELS 3,
# 16 MOTION, 17 Frames, 18 Frame Time, 19-21 the frames
LINES = GOOD.split("\n")
assert LINES[15] == "MOTION" and LINES[18].startswith("0 1 2")


def _replace_line(n: int, new: str) -> str:
    lines = list(LINES)
    lines[n - 1] = new
    return "\n".join(lines)


BAD = [
    ("empty", b"", None, "empty"),
    ("whitespace_only", b" \n\t \r\n  \n", None, "empty"),
    ("truncated_hierarchy", "\n".join(LINES[:9]) + "\n", 9, "end of file"),
    ("hierarchy_only", "\n".join(LINES[:15]) + "\n", 15, "end of file"),
    ("motion_without_frames", "\n".join(LINES[:16]) + "\n", 16, "end of file"),
    ("truncated_mid_motion", GOOD[:GOOD.index("2 3 4 12") + 5], 21, "values"),
    ("fewer_values", _replace_line(20, "1 2 3 11 21 31 2 3"), 20, "8 values"),
    ("more_values", _replace_line(19, "0 1 2 10 20 30 1 2 3 4"), 19, "10 values"),
    ("frame_split_over_two_lines", _replace_line(20, "1 2 3 11\n21 31 2 3 4"), 20, "values"),
    ("fewer_frames_than_declared", GOOD.replace("Frames: 3", "Frames: 5"), 22, "declares 5"),
    ("absurd_frame_count", GOOD.replace("Frames: 3", "Frames: 1000000000000"), 22,
     "declares 1000000000000"),
    ("two_extra_frames", GOOD + "5 5 5 5 5 5 5 5 5\n6 6 6 6 6 6 6 6 6\n", 23, "declares 3"),
    ("nan", _replace_line(20, "1 2 3 nan 21 31 2 3 4"), 20, "NaN"),
    ("NaN_mixed_case", _replace_line(19, "0 1 2 10 NaN 30 1 2 3"), 19, "NaN"),
    ("inf", _replace_line(21, "2 3 4 12 22 32 3 4 inf"), 21, "infinite"),
    ("minus_infinity", _replace_line(21, "2 3 4 12 22 32 3 4 -Infinity"), 21, "infinite"),
    ("overflow", _replace_line(20, "1 2 3 1e999 21 31 2 3 4"), 20, "infinity"),
    ("non_numeric", _replace_line(20, "1 2 3 eleven 21 31 2 3 4"), 20, "not a number"),
    ("comma_decimal", _replace_line(20, "1 2 3 11,5 21 31 2 3 4"), 20, "not a number"),
    ("unicode_digit", _replace_line(20, "1 2 3 \u0661 21 31 2 3 4"), 20, "not a number"),
    ("unknown_channel", _replace_line(9, "  CHANNELS 3 Zrotation Xscale Yrotation"), 9, "Xscale"),
    ("two_rotation_channels", _replace_line(9, "  CHANNELS 2 Zrotation Xrotation"), 9, "rotation"),
    ("channel_count_mismatch", _replace_line(9, "  CHANNELS 4 Zrotation Xrotation Yrotation"), 9,
     "declares 4"),
    ("binary_garbage", bytes(range(256)) * 8, None, "binary"),
    ("non_utf8_garbage", bytes(range(128, 256)) * 8, 1, "UTF-8"),
    ("text_garbage", "lorem ipsum dolor\nsit amet\n", 1, "HIERARCHY"),
    ("non_utf8_name", _replace_line(6, "  JOINT Ch\udce9st").encode("utf-8", "surrogateescape"), 6,
     "UTF-8"),
    ("frame_time_zero", GOOD.replace("Frame Time: 0.01", "Frame Time: 0"), 18, "positive"),
    ("frame_time_negative", GOOD.replace("Frame Time: 0.01", "Frame Time: -0.01"), 18, "positive"),
    ("frame_time_text", GOOD.replace("Frame Time: 0.01", "Frame Time: fast"), 18, "not a number"),
    ("frames_negative", GOOD.replace("Frames: 3", "Frames: -3"), 17, "negative"),
    ("frames_not_a_number", GOOD.replace("Frames: 3", "Frames: three"), 17, "whole number"),
    ("duplicate_joint_names", _replace_line(6, "  JOINT Hips"), 6, "duplicate"),
    ("second_root", GOOD.replace("MOTION", "ROOT Other\n{\n}\nMOTION"), 16, "ROOT"),
    ("second_channels_line", _replace_line(8, "    CHANNELS 3 Zrotation Xrotation Yrotation"), 9,
     "second CHANNELS"),
    ("missing_offset", "\n".join(LINES[:7] + LINES[8:]), 13, "no OFFSET"),
    ("offset_nan", _replace_line(8, "    OFFSET 0 nan 0"), 8, "OFFSET"),
    ("unclosed_brace", GOOD.replace("  }\n}\nMOTION", "  }\nMOTION"), 15, "MOTION"),
    ("nul_in_motion", GOOD.replace("1 2 3 11", "1 2 3 1\x001"), None, "binary"),
]


@pytest.mark.parametrize("name, content, line, fragment", BAD, ids=[b[0] for b in BAD])
def test_bad_input_raises_bvh_error(name, content, line, fragment, tmp_path):
    path = write(tmp_path / f"{name}.bvh", content)
    with pytest.raises(BvhError) as e:
        read_bvh(path)
    msg = str(e.value)
    assert str(path) in msg, msg
    assert fragment.lower() in msg.lower(), msg
    if line is not None:
        assert re.search(rf"\bline {line}\b", msg), msg
    # parsing the same bytes from memory gives the same message (but for the name)
    data = content if isinstance(content, bytes) else content.encode()
    with pytest.raises(BvhError) as e2:
        parse_bvh(data, "memory.bvh")
    assert str(e2.value).replace("memory.bvh", str(path)) == msg


def test_bad_input_in_a_large_file(tmp_path):
    """The streaming path (files over 1 MB) names the same lines."""
    joints = mixed_skeleton()
    rows = _frames_for(joints, 5000, seed=6)
    text = bvh_text(joints, rows)
    assert len(text) > bvh._HEAD_BYTES
    lines = text.split("\n")
    first_frame = lines.index("MOTION") + 4  # 1-based number of the first frame line
    cases = {
        "nan": (lambda ls: ls.__setitem__(first_frame + 3000 - 1, ls[first_frame + 3000 - 1]
                                          .replace(" ", " nan ", 1)), first_frame + 3000, "NaN"),
        "truncated": (lambda ls: ls.__setitem__(slice(first_frame + 3500 - 1, None),
                                                [" ".join(ls[first_frame + 3500 - 1].split()[:3])]),
                      first_frame + 3500, "values"),
        "short": (lambda ls: ls.__setitem__(slice(first_frame + 4900 - 1, None), [""]), None,
                  "declares 5000"),
        "cr_only_and_text": (lambda ls: ls.__setitem__(first_frame + 10 - 1, "x"), first_frame + 10,
                             "not a number"),
    }
    for name, (mutate, line, fragment) in cases.items():
        ls = list(lines)
        mutate(ls)
        new = "\n".join(ls)
        if name == "cr_only_and_text":
            new = new.replace("\n", "\r")
        path = write(tmp_path / f"large_{name}.bvh", new)
        with pytest.raises(BvhError) as e:
            read_bvh(path)
        msg = str(e.value)
        assert str(path) in msg and fragment in msg, msg
        if line is not None:
            assert f"line {line}:" in msg, msg


def test_missing_file_and_directory(tmp_path):
    missing = tmp_path / "nope.bvh"
    with pytest.raises(BvhError, match=re.escape(str(missing))):
        read_bvh(missing)
    with pytest.raises(BvhError, match="directory") as e:
        read_bvh(tmp_path)
    assert str(tmp_path) in str(e.value)


def test_bvh_error_is_a_value_error():
    assert issubclass(BvhError, ValueError)


# ----------------------------------------------------------------------------------- writer


def _motion(joints: list[J], rows) -> Motion:
    return parse_bvh(bvh_text(joints, rows), "synthetic.bvh")


def _written_rows(text: str) -> np.ndarray:
    body = text.split("Frame Time:", 1)[1].split("\n", 1)[1]
    return np.array([[float(x) for x in line.split()] for line in body.splitlines() if line.strip()])


def test_writer_uses_each_joints_channel_order():
    joints = mixed_skeleton()
    rng = np.random.default_rng(7)
    rows = []
    base = None
    for t in range(20):  # smooth motion, middle angles away from +-90: written back as given
        row = []
        for j in joints:
            for c in j.channels:
                row.append(rng.uniform(-40, 40))
        row = np.round(np.array(row) if base is None else base + 0.5 * t, 6)
        base = row if base is None else base
        rows.append(list(row))
    m = _motion(joints, rows)
    text = format_bvh(m)
    assert np.abs(_written_rows(text) - np.array(rows)).max() < 1.5e-6
    # and if the motion's rotations are replaced, the new ones are written in each joint's order
    m2 = m.copy(rotations=m.rotations[:, :, [0, 1, 2, 3]] * -1.0)  # -q: the same rotations
    assert np.abs(_written_rows(format_bvh(m2)) - np.array(rows)).max() < 1.5e-6


def _matrices(q: np.ndarray) -> np.ndarray:
    return rot.to_matrix(rot.normalize(q))


@pytest.mark.parametrize("order", ORDERS)
def test_writer_exact_at_and_next_to_gimbal_lock(order):
    sk = Skeleton(("r",), np.array([-1]), np.zeros((1, 3)), (rot_channels(order),))
    middles = [90.0, -90.0, 90.0 - 1e-7, -90.0 + 1e-7, 90.0 + 1e-7, -90.0 - 1e-7,
               np.degrees(np.pi / 2 - 1e-7), np.degrees(-np.pi / 2 + 1e-7)]
    rng = np.random.default_rng(8)
    angles = np.array([[rng.uniform(-180, 180), b, rng.uniform(-180, 180)] for b in middles * 4])
    q = rot.euler_to_quat(np.radians(angles), order)[:, None]
    motion = Motion(sk, q, np.zeros((len(q), 1, 3)), 0.01)
    values = bvh.pose_to_channels(sk, motion.rotations, motion.translations)
    assert np.isfinite(values).all()
    back, _ = bvh.channels_to_pose(sk, values)
    assert np.abs(_matrices(back) - _matrices(q)).max() < 1e-9
    # written as text (6 decimals of a degree) and read back
    again = parse_bvh(format_bvh(motion))
    assert np.abs(_matrices(again.rotations) - _matrices(q)).max() < 1e-6
    # exactly at the lock the first angle takes the coupled turn and the last is 0
    single = Motion(sk, q[:1], np.zeros((1, 1, 3)), 0.01)
    v = bvh.pose_to_channels(sk, single.rotations, single.translations)[0]
    assert abs(abs(v[1]) - 90.0) < 1e-6 and abs(v[2]) < 1e-6


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("axis", ["X", "Y", "Z", "tilted"])
def test_writer_continuous_through_720_degree_spin(order, axis):
    step = 3.0
    turn = np.radians(np.arange(0.0, 720.0 + step, step))
    vec = {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1], "tilted": [0.3, 0.8, -0.52]}[axis]
    vec = np.array(vec, dtype=float) / np.linalg.norm(vec)
    q = rot.from_axis_angle(np.broadcast_to(vec, (len(turn), 3)), turn)[:, None]
    sk = Skeleton(("r",), np.array([-1]), np.zeros((1, 3)), (rot_channels(order),))
    motion = Motion(sk, q, np.zeros((len(q), 1, 3)), 1 / 120)
    text = format_bvh(motion)
    written = _written_rows(text)
    jumps = np.abs(np.diff(written, axis=0))
    assert jumps.max() < 180.0  # never a 360 (or 180) degree jump
    if axis != "tilted":  # a spin about one of the order's axes is a ramp in that channel only
        assert jumps.max() <= step + 1e-5
        k = order.index(axis)
        assert abs(abs(written[-1, k] - written[0, k]) - 720.0) < 1e-5
    back = parse_bvh(text)
    assert np.abs(_matrices(back.rotations) - _matrices(q)).max() < 1e-6


def test_pose_to_channels_continuous_across_conversion_pieces(monkeypatch):
    turn = np.radians(np.arange(0.0, 1440.0, 0.7))
    q = rot.from_axis_angle(np.broadcast_to([0.0, 1.0, 0.0], (len(turn), 3)), turn)[:, None]
    sk = Skeleton(("r",), np.array([-1]), np.zeros((1, 3)), (rot_channels("XYZ"),))
    whole = bvh.pose_to_channels(sk, q, np.zeros((len(q), 1, 3)))
    monkeypatch.setattr(bvh_channels, "_CONVERT_ROWS", 97)
    pieces = bvh.pose_to_channels(sk, q, np.zeros((len(q), 1, 3)))
    assert np.abs(whole - pieces).max() < 1e-9
    assert np.abs(np.diff(pieces, axis=0)).max() < 0.7 + 1e-6
    # the writer converts and formats in pieces too
    monkeypatch.setattr(bvh_writer, "_FORMAT_ROWS", 61)
    written = _written_rows(format_bvh(Motion(sk, q, np.zeros((len(q), 1, 3)), 0.01)))
    assert np.abs(written - whole).max() < 1e-6


def test_writer_refuses_nan_and_leaves_no_file(tmp_path):
    m = _motion(mixed_skeleton(), _frames_for(mixed_skeleton(), 3))
    bad_rot = m.copy()
    bad_rot.rotations[1, 2] = np.nan
    bad_pos = m.copy()
    bad_pos.translations[2, 0, 1] = np.inf
    bad_time = m.copy()
    bad_time.frame_time = 0.0
    for bad in (bad_rot, bad_pos, bad_time):
        with pytest.raises(BvhError, match="NaN or infinite|frame time"):
            write_bvh(tmp_path / "out.bvh", bad)
        with pytest.raises(BvhError):
            format_bvh(bad)
    assert list(tmp_path.iterdir()) == []


def _long_motion(n=3000) -> Motion:
    joints = mixed_skeleton()
    return _motion(joints, _frames_for(joints, n, seed=9))


def test_write_is_atomic_when_formatting_fails(tmp_path, monkeypatch):
    m = _long_motion()
    real = bvh.format_fixed6
    calls = []

    def failing(values, newline=b"\n"):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk on fire")
        return real(values, newline)

    monkeypatch.setattr(bvh_writer, "format_fixed6", failing)
    target = tmp_path / "new.bvh"
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_bvh(target, m)
    assert list(tmp_path.iterdir()) == []  # no file, no temporary file
    # an existing file survives a failed write untouched, and is replaced by a complete one
    target.write_text("OLD")
    calls.clear()
    with pytest.raises(RuntimeError):
        write_bvh(target, m)
    assert target.read_text() == "OLD" and list(tmp_path.iterdir()) == [target]
    monkeypatch.setattr(bvh_writer, "format_fixed6", real)
    write_bvh(target, m)
    assert list(tmp_path.iterdir()) == [target]
    assert read_bvh(target).n_frames == m.n_frames


def test_write_is_atomic_on_interrupt_and_rename_failure(tmp_path, monkeypatch):
    m = _long_motion(1500)
    target = tmp_path / "t.bvh"
    target.write_text("OLD")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(bvh_writer, "format_fixed6", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_bvh(target, m)
    assert target.read_text() == "OLD" and list(tmp_path.iterdir()) == [target]
    monkeypatch.undo()

    def no_rename(src, dst):
        raise OSError("read-only")

    monkeypatch.setattr(fileio.os, "replace", no_rename)
    with pytest.raises(OSError):
        write_bvh(target, m)
    assert target.read_text() == "OLD" and list(tmp_path.iterdir()) == [target]


def test_written_file_permissions(tmp_path):
    m = _motion(mixed_skeleton(), _frames_for(mixed_skeleton(), 2))
    new = tmp_path / "new.bvh"
    write_bvh(new, m)
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~fileio._UMASK
    old = tmp_path / "old.bvh"
    old.write_text("x")
    os.chmod(old, 0o640)
    write_bvh(old, m)
    assert stat.S_IMODE(old.stat().st_mode) == 0o640


def test_writer_fresh_hierarchy_when_skeleton_changes():
    m = _motion(mixed_skeleton(), _frames_for(mixed_skeleton(), 4))
    sk = m.skeleton
    longer = Skeleton(sk.names, sk.parents, sk.offsets * 2.0, sk.channels)
    # joints without position channels are translated by their OFFSET: keep the motion consistent
    trans = m.translations.copy()
    for k, chans in enumerate(sk.channels):
        if not any(c.endswith("position") for c in chans):
            trans[:, k] = longer.offsets[k]
    changed = m.copy(skeleton=longer, translations=trans)
    back = parse_bvh(format_bvh(changed))
    assert np.array_equal(back.skeleton.offsets, longer.offsets)
    assert np.abs(world_positions(back) - world_positions(changed)).max() < 1e-4
    # a motion that never came from a file
    bare = Motion(sk, m.rotations, m.translations, 1 / 30)
    back = parse_bvh(format_bvh(bare))
    assert back.skeleton.names == sk.names and back.skeleton.channels == sk.channels
    assert np.array_equal(back.skeleton.offsets, sk.offsets)
    assert abs(back.frame_time - 1 / 30) < 1e-12
    assert np.abs(world_positions(back) - world_positions(bare)).max() < 1e-4
    # a new frame time replaces the source's text
    faster = m.copy()
    faster.frame_time = 0.005
    assert "Frame Time: 0.005\n" in format_bvh(faster)


# ------------------------------------------------------------------- the '%.6f' formatter

EDGE = [0.0, -0.0, 1e-7, -1e-7, 4e-7, -4e-7, 5e-7, -5e-7, 6e-7, 0.0078125, -0.0078125, 1 / 64,
        0.5, -0.5, 999.9999994, 999.9999996, -999.9999996, 999.9999995, 1000.0, 9999999.4999,
        -9999999.4999, 9999999.9999996, -9999999.9999996, 9999999.999999, 12345.678901, 1e-300,
        -1e-300, 2.5e-6, 123.4565, 0.1234565]


def _percent(values: np.ndarray, nl: str = "\n") -> bytes:
    return "".join(" ".join("%.6f" % v for v in row) + nl for row in values).encode()


def test_format_fixed6_edge_values():
    v = np.array([EDGE, EDGE[::-1]])
    for nl in ("\n", "\r\n", "\r"):
        out = bvh.format_fixed6(v, nl.encode())
        if out is not None:
            assert out == _percent(v, nl)
        assert b"".join(bvh._format_rows(v, nl)) == _percent(v, nl)
    # -0.0 and negatives that round to zero are signed as '%.6f' signs them
    assert bvh.format_fixed6(np.array([[-0.0, -1e-9, 0.0]])) == b"-0.000000 -0.000000 0.000000\n"
    # a value too large, or non-finite, is left to '%'
    assert bvh.format_fixed6(np.array([[1e8]])) is None
    assert bvh.format_fixed6(np.array([[np.nan]])) is None


_VALUE = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, min_value=-1e7, max_value=1e7),
    st.floats(min_value=-1000, max_value=1000).map(lambda x: round(x, 6)),
    st.integers(-10**6, 10**6).map(lambda k: k / 2e6),  # exact halves of the last digit
    st.floats(min_value=-1e-5, max_value=1e-5),
    st.sampled_from(EDGE))


@st.composite
def _value_rows(draw):
    n, c = draw(st.integers(1, 6)), draw(st.integers(1, 8))
    return [[draw(_VALUE) for _ in range(c)] for _ in range(n)]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_value_rows())
def test_format_fixed6_matches_percent(rows):
    v = np.array(rows, dtype=np.float64)
    out = bvh.format_fixed6(v)
    if out is not None:
        assert out == _percent(v)
    assert b"".join(bvh._format_rows(v, "\r\n")) == _percent(v, "\r\n")


# --------------------------------------------------------------- random skeletons round trip

_CASES = {"position": ["position", "Position", "POSITION"], "rotation": ["rotation", "Rotation"]}


@st.composite
def _random_file(draw):
    n = draw(st.integers(1, 6))
    joints = []
    for k in range(n):
        chans = []
        if draw(st.booleans()):
            chans += [a + draw(st.sampled_from(_CASES["position"])) for a in
                      draw(st.permutations("XYZ"))[:draw(st.integers(1, 3))]]
        if k == 0 or draw(st.integers(0, 4)) > 0:
            rots = [a + draw(st.sampled_from(_CASES["rotation"])) for a in draw(st.permutations("XYZ"))]
            chans = rots + chans if draw(st.booleans()) else chans + rots
        offset = tuple(draw(st.floats(-20, 20).map(lambda x: round(x, 4))) for _ in range(3))
        # BVH lists joints depth first: the parent is the previous joint or one of its ancestors
        chain = [k - 1]
        while k and joints[chain[-1]].parent >= 0:
            chain.append(joints[chain[-1]].parent)
        parent = -1 if k == 0 else draw(st.sampled_from(chain))
        joints.append(J(f"j{k}:x", parent, offset, tuple(chans)))
    t = draw(st.integers(0, 5))
    rows = []
    for _ in range(t):
        row = []
        for j in joints:
            for c in j.channels:
                lim = 100 if c.lower().endswith("position") else 720
                row.append(draw(st.floats(-lim, lim).map(lambda x: round(x, 6))))
        rows.append(row)
    return joints, rows


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_random_file())
def test_random_skeletons_read_and_round_trip(case):
    joints, rows = case
    text = bvh_text(joints, rows)
    m = parse_bvh(text)
    _assert_matches(m, joints, rows, tol=1e-12)
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.channels == m.skeleton.channels
    if rows:
        assert np.abs(world_positions(back) - world_positions(m)).max() < 1e-4
        assert np.abs(_matrices(back.rotations) - _matrices(m.rotations)).max() < 1e-6
