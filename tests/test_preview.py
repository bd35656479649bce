"""Stick-figure previews: frame counts and sizes, panels, contact sheets, time sync, wild files, errors.

Renders are kept tiny (a few frames, panels of a few dozen pixels): the machine is shared.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import synthetic
from msxfer import parse_bvh, read_bvh
from msxfer.bvh import BvhError
from msxfer.preview import PreviewError, frames, render, render_files
from msxfer.preview.geometry import limb_side
from msxfer.preview.scene import Scene


def clip(style="calm", frames_=45, fps=30.0, **kw):
    values = synthetic.channel_values(style, frames_, fps, **kw)
    return parse_bvh(synthetic.bvh_text(values, 1.0 / fps), f"<{style}@{fps:g}>")


def n_preview(duration_s, fps):
    return math.ceil(duration_s * fps - 1e-6) + 1


def panels(arr, n, size):
    return [arr[..., i * size:(i + 1) * size, :] for i in range(n)]


# ---------------------------------------------------------------------------------------- output files


def test_gif_frame_count_and_pixel_size(tmp_path):
    a, b = clip("calm"), clip("wild")
    out = tmp_path / "cmp.gif"
    info = render([a, b], ["calm", "wild"], out, fps=10, size=48)
    expected = n_preview(44 / 30, 10)  # 1.47 s at 10 fps: 0.0 .. 1.4, and the end
    with Image.open(out) as im:
        assert im.size == (96, 48)
        assert im.n_frames == expected
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
    assert info["frames"] == expected and info["size"] == [96, 48] and info["panels"] == 2
    assert info["source_frames"] == [45, 45] and not info["subsampled"] and info["note"] == ""
    assert sum(delays) == 100 * expected  # real-time playback


def test_gif_non_integer_centiseconds_keep_real_speed(tmp_path):
    out = tmp_path / "a.gif"
    info = render([clip(frames_=31)], ["a"], out, fps=15, size=32)
    with Image.open(out) as im:
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
    assert set(delays) <= {60, 70} and abs(sum(delays) - 1000 * info["frames"] / 15) <= 10


def test_frame_budget_subsamples_with_a_note(tmp_path):
    info = render([clip(frames_=90)], None, tmp_path / "a.gif", fps=15, size=32, max_frames=5)
    assert info["subsampled"] and "budget" in info["note"] and info["frames"] <= 5
    assert info["frame_ms"] > 1000 / 15 * 2  # each frame stands for several preview frames
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == info["frames"]


def test_contact_sheet_size_for_every_k(tmp_path):
    a, b, c = clip("calm"), clip("wild"), clip("stiff")
    n = n_preview(44 / 30, 15)
    for k in (4, 7):
        out = tmp_path / f"sheet{k}.png"
        info = render([a, b, c], ["a", "b", "c"], out, fps=15, size=32, every=k)
        cols = len(range(0, n, k))
        with Image.open(out) as im:
            assert im.size == (cols * 32, 3 * 32)
        assert info["frames"] == cols and info["size"] == [cols * 32, 96]
    # default: about 8 per row; overlay: one row
    info = render([a, b], None, tmp_path / "o.png", fps=15, size=32, overlay=True)
    assert info["size"][1] == 32 and 2 <= info["frames"] <= 9


def test_mp4_without_encoder_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if not installed
    with pytest.raises(PreviewError, match="imageio-ffmpeg"):
        render([clip()], ["a"], tmp_path / "a.mp4", size=32)
    assert list(tmp_path.iterdir()) == []


def test_mp4_when_the_encoder_is_installed(tmp_path):
    iio = pytest.importorskip("imageio_ffmpeg")
    info = render([clip(frames_=20)], ["a"], tmp_path / "a.mp4", fps=10, size=33)
    reader = iio.read_frames(str(tmp_path / "a.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == (34, 34) and sum(1 for _ in reader) == info["frames"]


# ---------------------------------------------------------------------------------------- pictures


def test_different_motions_differ_and_the_same_motion_twice_is_identical():
    a, b = clip("calm"), clip("stiff", phase=1.5)
    f = frames([a, b, a], ["x", "x", "x"], fps=10, size=48, max_frames=4)
    assert f.shape == (4, 48, 144, 3) and f.dtype == np.uint8
    pa, pb, pa2 = panels(f, 3, 48)
    assert np.array_equal(pa, pa2)
    changed = np.any(pa != pb, axis=-1).mean()
    assert changed > 0.02  # a good share of the pixels
    assert f.min() < 100 and f.max() == 255  # something drawn on a white background


def test_labels_are_drawn_per_panel():
    a = clip()
    f = frames([a, a], ["left title", "another title"], fps=10, size=64, max_frames=1)
    p1, p2 = panels(f[0], 2, 64)
    assert not np.array_equal(p1[:12], p2[:12])  # the title band differs
    assert np.array_equal(p1[12:], p2[12:])


def test_120_and_30_fps_versions_play_in_sync():
    fast = clip(frames_=157, fps=120.0)  # the same curves over the same 1.3 s, sampled 4x as often
    slow = clip(frames_=40, fps=30.0)
    late = clip(frames_=40, fps=30.0, phase=0.8)  # what being out of sync looks like
    f = frames([fast, slow, late], ["m", "m", "m"], fps=12, size=64, max_frames=20).astype(np.int16)
    pf, ps, pl = panels(f, 3, 64)
    in_sync = np.abs(pf - ps).mean()
    out_of_sync = np.abs(pf - pl).mean()
    assert in_sync < 0.15 * out_of_sync


def test_figure_is_upright_with_feet_on_the_ground():
    m = clip()
    scene = Scene([m], ["a"], fps=10, size=64, overlay=False, follow=True, joint_names=False, max_frames=20,
                  every=None, sheet=False)
    tr = scene.tracks[0]
    pix = tr.pixels
    head, hips = pix[:, tr.names.index("Head")], pix[:, tr.names.index("Hips")]
    feet = pix[:, [tr.names.index("LeftLeg"), tr.names.index("RightLeg")]]
    assert np.all(head[:, 1] > hips[:, 1]) and np.all(hips[:, 1] > feet[..., 1].max(1))
    assert np.all(pix >= 0) and np.all(pix <= 64)  # the whole figure in the panel
    # lowest joint on the ground: the ground point under it projects to the same pixel
    from msxfer.motion import world_positions
    assert scene.ground == pytest.approx(world_positions(m)[..., 1].min(), abs=1.0)


def test_fixed_camera_and_overlay_and_names_render():
    a, b = clip(), clip("wild")
    follow = frames([a], ["a"], fps=5, size=40, max_frames=3)
    fixed = frames([a], ["a"], fps=5, size=40, max_frames=3, follow=False)
    assert follow.shape == fixed.shape and not np.array_equal(follow, fixed)
    over = frames([a, b], ["a", "b"], fps=5, size=40, max_frames=3, overlay=True, joint_names=True)
    assert over.shape == (3, 40, 40, 3)


def test_limb_sides():
    left = ["LeftUpLeg", "mixamorig:LeftArm", "LHipJoint", "lShldr", "lhip", "Bip01_L_Thigh", "UpperLeg_L",
            "finger1-1.L", "levator02.l", "__lthumb", "DEF_BN_Arm_L_01", "RearLeftLeg"]
    right = ["RightFoot", "RThumb", "rThigh", "relbow", "Foot_R", "eye.r", "rthumbBase"]
    centre = ["Hips", "LowerBack", "Spine1", "root", "joint_Root", "Neck", "lowerarm01", "End", "Head", "ring"]
    assert [limb_side(n) for n in left] == [1] * len(left)
    assert [limb_side(n) for n in right] == [-1] * len(right)
    assert [limb_side(n) for n in centre] == [0] * len(centre)


# ---------------------------------------------------------------------------------------- wild files


def test_every_readable_wild_file_renders(wild_dir):
    done = 0
    for path in sorted(wild_dir.glob("*.bvh")):
        try:
            m = read_bvh(path)
        except BvhError:
            continue
        if m.n_frames == 0:
            continue
        f = frames([m], [path.stem], size=24, max_frames=2)
        assert f.shape == ((1 if m.n_frames == 1 else 2), 24, 24, 3), path.name
        assert f.min() < 160, path.name  # something was drawn
        done += 1
    assert done >= 30


def test_bandai_root_marker_is_not_drawn(wild_dir):
    m = read_bvh(wild_dir / "bandai1_bow_active_001.bvh")
    scene = Scene([m], ["b"], fps=5, size=32, overlay=False, follow=True, joint_names=False, max_frames=2,
                  every=None, sheet=False)
    assert "joint_Root" not in scene.tracks[0].names and "Hips" in scene.tracks[0].names


def test_zero_frame_file_names_the_file(wild_dir, tmp_path):
    path = wild_dir / "derived_zero_frames.bvh"
    with pytest.raises(PreviewError, match="derived_zero_frames.bvh"):
        render_files([path], tmp_path / "z.gif")
    with pytest.raises(PreviewError, match="derived_zero_frames.bvh"):
        frames([clip(), read_bvh(path)], ["a", "b"], size=32)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------- bad input


def test_bad_requests_are_clear_errors(tmp_path):
    m = clip(frames_=10)
    with pytest.raises(PreviewError, match="does not exist"):
        render([m], ["a"], tmp_path / "missing" / "a.gif", size=32)
    with pytest.raises(PreviewError, match="unknown output type '.avi'"):
        render([m], ["a"], tmp_path / "a.avi", size=32)
    with pytest.raises(PreviewError, match="unknown output type"):
        render([m], ["a"], tmp_path / "a", size=32)
    with pytest.raises(PreviewError, match="2 labels for 1 motion"):
        render([m], ["a", "b"], tmp_path / "a.gif", size=32)
    with pytest.raises(PreviewError, match="1 labels for 2 files"):
        render_files(["x.bvh", "y.bvh"], tmp_path / "a.gif", labels=["a"])
    with pytest.raises(PreviewError, match="no motions"):
        render([], [], tmp_path / "a.gif")
    for bad in (dict(size=4), dict(fps=0), dict(max_frames=0), dict(every=0), dict(size=3.5)):
        with pytest.raises(PreviewError):
            render([m], ["a"], tmp_path / "a.gif", **bad)
    (tmp_path / "d.gif").mkdir()
    with pytest.raises(PreviewError, match="is a folder"):
        render([m], ["a"], tmp_path / "d.gif", size=32)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.gif"]


def test_output_is_atomic(tmp_path, monkeypatch):
    out = tmp_path / "a.gif"
    out.write_bytes(b"old")
    from msxfer.preview import drawing

    calls = []
    real = drawing.Panel.draw

    def failing(self, k, t):
        calls.append(k)
        if k == 2:
            raise RuntimeError("disk on fire")
        return real(self, k, t)

    monkeypatch.setattr(drawing.Panel, "draw", failing)
    for name in ("a.gif", "a.png"):
        target = tmp_path / name
        with pytest.raises(RuntimeError):
            render([clip(frames_=60)], ["a"], target, fps=10, size=32)
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]  # no temporary files left
    monkeypatch.undo()
    render([clip(frames_=10)], ["a"], out, fps=10, size=32)
    with Image.open(out) as im:
        assert im.format == "GIF"


def test_render_files_reads_and_labels(tmp_path, wild_dir):
    info = render_files([wild_dir / "bvh_anim_simple.bvh", wild_dir / "fairmotion_sinusoidal.bvh"],
                        tmp_path / "s.png", fps=5, size=24, every=2)
    assert info["panels"] == 2 and Path(info["output"]).exists()
    with pytest.raises(BvhError):
        render_files([wild_dir / "broken_head_double_offset.bvh"], tmp_path / "b.gif")
