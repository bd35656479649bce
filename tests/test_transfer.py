"""The inference pipeline on all 56 Xia test clips with the shipped checkpoint.

Only invariants are checked (the shipped checkpoint will be replaced by a better one): the output has
the content's skeleton, header, frame count, frame time, root path and heading; no NaN, unit
quaternions; strength 0 and the clip's own style return the clip.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import synthetic
from msxfer import features as feat
from msxfer import load_checkpoint, read_bvh, write_bvh
from msxfer import rotations as rot
from msxfer.motion import forward_kinematics, world_positions
from msxfer.pipeline import TransferError, min_frames, style_from_bank, style_from_motions, transfer

POS_TOL = 1e-3  # file units


@pytest.fixture(scope="module")
def ck():
    return load_checkpoint()


@pytest.fixture(scope="module")
def clips(xia_dir):
    """(path, style, motion) of the 56 test-split files."""
    style_of = synthetic.manifest_column(xia_dir, "style")
    files = synthetic.manifest_files(xia_dir, "aberman_split", "test")
    assert len(files) == 56
    return [(p, style_of[p.name], read_bvh(p)) for p in files]


@pytest.fixture(scope="module")
def style_stats(clips, ck):
    """Style statistics of the first test clip of each style."""
    first = {}
    for p, s, m in clips:
        first.setdefault(s, (m, str(p)))
    assert len(first) == 8
    return {s: style_from_motions([mp], ck) for s, mp in first.items()}


@pytest.fixture(scope="module")
def transferred(clips, style_stats, ck, tmp_path_factory):
    """Each content with the style of the next style in the list (a clip of another content), written."""
    names = sorted(style_stats)
    out_dir = tmp_path_factory.mktemp("styled")
    results = []
    for p, s, m in clips:
        target = names[(names.index(s) + 1) % len(names)]
        out = transfer(m, style_stats[target], ck, 1.0, str(p))
        path = out_dir / p.name
        write_bvh(path, out)
        results.append((p, m, out, path))
    return results


def _header(text: str) -> str:
    """Everything up to and including the ``Frame Time`` line."""
    i = text.index("Frame Time")
    return text[: text.index("\n", i) + 1]


def _yaw_error(a, b, tj: int) -> float:
    wa, _ = forward_kinematics(a)
    wb, _ = forward_kinematics(b)
    d = rot.yaw_angle(wa[:, tj]) - rot.yaw_angle(wb[:, tj])
    return float(np.abs(np.angle(np.exp(1j * d))).max())


def test_output_has_the_contents_skeleton_and_frames(transferred):
    for p, m, out, _ in transferred:
        sk, so = m.skeleton, out.skeleton
        assert so.names == sk.names and so.channels == sk.channels, p.name
        assert np.array_equal(so.parents, sk.parents) and np.array_equal(so.offsets, sk.offsets), p.name
        assert out.n_frames == m.n_frames and out.frame_time == m.frame_time, p.name


def test_the_style_changes_something(transferred):
    """Not a quality check: only that the pipeline is not the identity (else the other checks are empty)."""
    moved = [np.abs(world_positions(out) - world_positions(m)).max() for _, m, out, _ in transferred]
    assert np.median(moved) > 10 * POS_TOL


def test_written_file_keeps_header_and_frame_time_text_exactly(transferred):
    for p, m, _, path in transferred:
        src, dst = p.read_text(), path.read_text()
        assert _header(dst) == _header(src), p.name
        frames = [line for line in dst[len(_header(dst)):].splitlines() if line.strip()]
        assert len(frames) == m.n_frames, p.name
        again = read_bvh(path)
        assert again.n_frames == m.n_frames and again.frame_time == m.frame_time
        assert again.skeleton.names == m.skeleton.names
        assert np.array_equal(again.skeleton.offsets, m.skeleton.offsets)


def test_root_translations_are_the_contents(transferred):
    for p, m, out, path in transferred:
        assert np.array_equal(out.translations, m.translations), p.name
        again = read_bvh(path)
        assert np.abs(again.root_positions - m.root_positions).max() < 1e-5, p.name


def _facing_error(a, b, rig) -> float:
    """Largest angle (radians) between the headings ``Rig.facing`` reads in ``a`` and ``b``."""
    dot = np.abs(np.sum(rig.facing(a) * rig.facing(b), axis=-1))
    return float(2 * np.arccos(np.clip(dot, 0.0, 1.0)).max())


def test_trajectory_heading_is_the_contents(transferred, ck):
    """The output's heading is the content's, exactly, as the checkpoint reads its own hips (for a file
    read through a rig: every file, with motion frames). The yaw of the hips' own world rotation,
    which depends on the file's joint axes, stays within 0.05 radians (3 degrees)."""
    from msxfer.rig import checkpoint_rig

    rigs = {p.name: checkpoint_rig(m, ck) for p, m, _, _ in transferred}
    exact = {p.name: _yaw_error(out, m, ck.tj) if rigs[p.name] is None else _facing_error(out, m, rigs[p.name])
             for p, m, out, _ in transferred}
    bad = {k: v for k, v in exact.items() if v > 1e-6}
    assert not bad, f"heading differs (radians): {dict(list(bad.items())[:5])}"
    raw = {p.name: _yaw_error(out, m, ck.tj) for p, m, out, _ in transferred}
    assert max(raw.values()) < 0.05, max(raw.items(), key=lambda kv: kv[1])
    for p, m, _, path in transferred[:5]:
        rig = rigs[p.name]
        assert (_yaw_error(read_bvh(path), m, ck.tj) if rig is None else _facing_error(read_bvh(path), m, rig)) < 1e-5


def test_no_nan_and_unit_quaternions(transferred):
    for p, _, out, path in transferred:
        assert np.all(np.isfinite(out.rotations)) and np.all(np.isfinite(out.translations)), p.name
        assert np.abs(np.linalg.norm(out.rotations, axis=-1) - 1).max() < 1e-9, p.name
    for p, _, _, path in transferred[:: 8]:
        text = path.read_text().lower()
        assert "nan" not in text and "inf" not in text, p.name


def test_strength_zero_returns_the_content(clips, style_stats, ck, tmp_path):
    names = sorted(style_stats)
    for k, (p, s, m) in enumerate(clips):
        other = names[(names.index(s) + 3) % len(names)]
        out = transfer(m, style_stats[other], ck, 0.0, str(p))
        err = np.abs(world_positions(out) - world_positions(m)).max()
        assert err < POS_TOL, f"{p.name}: {err}"
        if k % 11 == 0:  # written and re-read
            write_bvh(tmp_path / p.name, out)
            again = read_bvh(tmp_path / p.name)
            assert np.abs(world_positions(again) - world_positions(m)).max() < POS_TOL, p.name


def test_own_style_returns_the_content(clips, ck, tmp_path):
    for k, (p, _, m) in enumerate(clips):
        own = style_from_motions([(m, str(p))], ck)
        out = transfer(m, own, ck, 1.0, str(p))
        err = np.abs(world_positions(out) - world_positions(m)).max()
        assert err < POS_TOL, f"{p.name}: {err}"
        if k % 11 == 0:
            write_bvh(tmp_path / p.name, out)
            assert np.abs(world_positions(read_bvh(tmp_path / p.name)) - world_positions(m)).max() < POS_TOL


def test_strength_is_a_dial(clips, style_stats, ck):
    p, s, m = clips[0]
    st = style_stats[sorted(set(style_stats) - {s})[0]]
    full = world_positions(transfer(m, st, ck, 1.0))
    half = world_positions(transfer(m, st, ck, 0.5))
    base = world_positions(m)
    assert np.abs(half - base).max() > 10 * POS_TOL and np.abs(half - full).max() > 10 * POS_TOL


def _cut(m, n: int, start: int = 0):
    return m.copy(rotations=m.rotations[start:start + n], translations=m.translations[start:start + n])


def test_style_clip_shorter_or_longer_than_the_content(clips, ck):
    by_len = sorted(clips, key=lambda c: c[2].n_frames)
    short_content, long_content = by_len[0][2], by_len[-1][2]
    assert long_content.n_frames > 3 * short_content.n_frames
    long_style = style_from_motions([(long_content, "long")], ck)
    short_style = style_from_motions([(_cut(long_content, 40), "short")], ck)  # 10 model frames
    for content, st in ((short_content, long_style), (long_content, short_style)):
        out = transfer(content, st, ck)
        assert out.n_frames == content.n_frames and np.all(np.isfinite(out.rotations))


def test_clip_shorter_than_min_frames_names_the_minimum(clips, ck):
    m = clips[0][2]
    need = min_frames(ck)
    # the shortest 120 fps cut that the model accepts, found by the model-rate frame count
    n = next(k for k in range(2, 200) if feat.resample(_cut(m, k), ck.fps).n_frames >= need)
    st = style_from_bank(ck.style_names[0], ck)
    assert transfer(_cut(m, n), st, ck).n_frames == n
    style_from_motions([(_cut(m, n), "ok")], ck)
    for role in ("content", "style"):
        with pytest.raises(TransferError, match=rf"at least {need} frames") as e:
            if role == "content":
                transfer(_cut(m, n - 1), st, ck, name="tiny.bvh")
            else:
                style_from_motions([(_cut(m, n - 1), "tiny.bvh")], ck)
        assert "tiny.bvh" in str(e.value) and f"{ck.fps:g} fps" in str(e.value)


@pytest.mark.parametrize("fps", [60.0, 24.0])
def test_content_at_another_frame_rate_keeps_its_own(clips, style_stats, ck, tmp_path, fps):
    p, s, m = clips[1]
    src = tmp_path / f"c{fps:g}.bvh"
    write_bvh(src, feat.resample(m, fps))
    content = read_bvh(src)
    assert content.fps == pytest.approx(fps, rel=1e-6)
    st = style_stats[sorted(set(style_stats) - {s})[0]]
    out = transfer(content, st, ck, 1.0, str(src))
    assert out.n_frames == content.n_frames and out.frame_time == content.frame_time
    dst = tmp_path / f"out{fps:g}.bvh"
    write_bvh(dst, out)
    assert _header(dst.read_text()) == _header(src.read_text())
    assert np.abs(world_positions(out) - world_positions(content)).max() > 10 * POS_TOL
    assert np.abs(world_positions(transfer(content, st, ck, 0.0)) - world_positions(content)).max() < POS_TOL


def test_a_skeleton_that_cannot_be_mapped_says_what_is_missing(wild_dir, ck):
    from msxfer.rig import RigError

    m = read_bvh(wild_dir / "ganimator_crab_dance.bvh")
    st = style_from_bank(ck.style_names[0], ck)
    for call in (lambda: transfer(m, st, ck, name="crab.bvh"), lambda: style_from_motions([(m, "crab.bvh")], ck)):
        with pytest.raises(RigError) as e:
            call()
        msg = str(e.value)
        assert msg.startswith("crab.bvh: not a humanoid") and "\n" not in msg
        assert "no joint found for the head, left hand, left foot" in msg and "--joint-map" in msg


def test_same_joints_other_bone_lengths_are_accepted(clips, style_stats, ck):
    p, s, m = clips[2]
    sk = m.skeleton
    longer = type(sk)(sk.names, sk.parents, sk.offsets * 1.3, sk.channels)
    content = m.copy()
    content.skeleton = longer
    content.translations[:, 1:] *= 1.3
    out = transfer(content, style_stats[sorted(set(style_stats) - {s})[0]], ck)
    assert np.array_equal(out.skeleton.offsets, longer.offsets)


@pytest.fixture(scope="module")
def bandai_ck(bandai_dir, tmp_path_factory):
    """A tiny model trained 3 steps on Bandai-Namco (22 joints, trajectory joint Hips under joint_Root)."""
    from msxfer.data import preprocess
    from msxfer.training import TrainConfig, run_training

    root = tmp_path_factory.mktemp("bandai")
    preprocess([bandai_dir], progress=False).save(root / "b.npz")
    run_training(root / "b.npz", root / "run", TrainConfig(steps=3, batch=8, device="cpu", seed=1),
                 dict(steps=2, width=16, heads=2, ff=32), progress=False)
    return load_checkpoint(root / "run" / "model.pt")


def _turned(m, degrees: float):
    y = rot.yaw_quat(np.radians(degrees))
    r, t = m.rotations.copy(), m.translations.copy()
    r[:, 0] = rot.multiply(y, r[:, 0])
    t[:, 0] = rot.rotate(y, t[:, 0])
    return m.copy(rotations=r, translations=t), y


def test_bandai_transfer_keeps_the_invariants(bandai_dir, bandai_ck):
    m = read_bvh(bandai_dir / "dataset-1_walk_active_001.bvh")
    assert bandai_ck.tj == 1
    st = style_from_bank("old", bandai_ck)
    out = transfer(m, st, bandai_ck)
    assert out.n_frames == m.n_frames and np.array_equal(out.translations, m.translations)
    assert np.array_equal(out.rotations[:, 0], m.rotations[:, 0]), "joint_Root carries placement only"
    assert np.abs(world_positions(out) - world_positions(m)).max() > 10 * POS_TOL
    assert np.abs(world_positions(transfer(m, st, bandai_ck, 0.0)) - world_positions(m)).max() < POS_TOL


def test_bandai_take_turned_at_its_top_root_gets_the_same_style(bandai_dir, bandai_ck):
    m = read_bvh(bandai_dir / "dataset-1_walk_active_001.bvh")
    turned, y = _turned(m, 90.0)
    st = style_from_bank("old", bandai_ck)
    a = rot.rotate(y, world_positions(transfer(m, st, bandai_ck)))
    b = world_positions(transfer(turned, st, bandai_ck))
    assert np.abs(a - b).max() < POS_TOL


def test_unknown_style_name_lists_the_known_ones(ck):
    with pytest.raises(TransferError, match="sleepy") as e:
        style_from_bank("sleepy", ck)
    for name in ck.style_names:
        assert name in str(e.value)


def test_named_style_from_the_bank(clips, ck):
    p, s, m = clips[3]
    out = transfer(m, style_from_bank("old", ck), ck)
    assert out.n_frames == m.n_frames and np.all(np.isfinite(out.rotations))


@pytest.mark.parametrize("strength", [float("nan"), float("inf")])
def test_non_finite_strength_is_refused(clips, ck, strength):
    with pytest.raises(TransferError, match="strength"):
        transfer(clips[0][2], style_from_bank("old", ck), ck, strength)


def test_transfer_does_not_modify_its_inputs(clips, style_stats, ck):
    p, s, m = clips[4]
    before_r, before_t = m.rotations.copy(), m.translations.copy()
    st = style_stats[sorted(set(style_stats) - {s})[0]]
    before_mean = st.mean.copy()
    transfer(m, st, ck)
    assert np.array_equal(m.rotations, before_r) and np.array_equal(m.translations, before_t)
    assert np.array_equal(st.mean, before_mean)


def test_outputs_are_written_next_to_nothing_else(transferred):
    folder = Path(transferred[0][3]).parent
    assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p, *_ in transferred)


def test_the_foot_lock_removes_the_sliding_the_transfer_adds(transferred, clips, style_stats, ck):
    from msxfer.evaluation import metrics as M
    from msxfer.judge import skeleton_height

    sk = clips[0][2].skeleton
    feet, scale = M.foot_joints(sk.names), skeleton_height(sk)
    names = sorted(style_stats)
    content, locked, free = [], [], []
    for (p, m, out, _), (_, s, _) in list(zip(transferred, clips))[::4]:
        unlocked = transfer(m, style_stats[names[(names.index(s) + 1) % len(names)]], ck, 1.0, str(p),
                            foot_lock=False, check=False)  # the model's own sliding, plausible or not
        pc = world_positions(m)
        c, o, share = M.foot_sliding(pc, world_positions(out), feet, m.fps, scale)
        if share:
            content.append(c)
            locked.append(o)
            free.append(M.foot_sliding(pc, world_positions(unlocked), feet, m.fps, scale)[1])
            assert np.array_equal(out.translations, unlocked.translations)
    content, locked, free = map(np.mean, (content, locked, free))
    assert free > 3 * content, "the check needs outputs that slide without the lock"
    assert locked < 1.5 * content, (content, locked, free)


def test_a_skeleton_whose_legs_are_not_found_is_warned_about(clips, style_stats, ck, monkeypatch):
    import importlib

    T = importlib.import_module("msxfer.pipeline")  # the module behind msxfer.transfer
    monkeypatch.setattr(T, "lock_feet_many", lambda jobs, **kw: [(j.output, {"legs": {}, "reason": "no leg found: test"})
                                                                 for j in jobs])
    _, s, m = clips[0]
    rest = load_checkpoint("xia")  # a file on the checkpoint's skeleton is not mapped: its legs are not found by role
    with pytest.warns(T.FootLockWarning, match="feet not locked: no leg found"):
        out = transfer(m, style_from_bank("old" if s != "old" else "sexy", rest), rest, 1.0, "walk.bvh")
    assert out.n_frames == m.n_frames


def test_a_take_styled_in_small_blocks_of_frames_has_the_bytes_of_one_pass(xia_dir, ck, tmp_path, monkeypatch):
    """The change, the forward kinematics and the foot lock's IK run in blocks of frames (memory on
    long takes); blocks far smaller than the take give the same bytes as one block."""
    import importlib

    from msxfer import motion
    from msxfer.footlock import solve

    T = importlib.import_module("msxfer.pipeline")
    clips = [read_bvh(p) for p in sorted(xia_dir.glob("neutral_*.bvh"))[:4]]
    rots, trans = [], []
    for c in clips:  # end to end, each moved to start where the last ended
        t = c.translations.copy()
        if trans:
            t[:, 0, [0, 2]] += trans[-1][-1, 0, [0, 2]] - t[0, 0, [0, 2]]
        rots.append(c.rotations)
        trans.append(t)
    take = tmp_path / "take.bvh"
    write_bvh(take, clips[0].copy(rotations=np.concatenate(rots), translations=np.concatenate(trans)))
    m = read_bvh(take)
    style = style_from_bank("old", ck)
    write_bvh(tmp_path / "one.bvh", transfer(m, style, ck))
    monkeypatch.setattr(T, "BLOCK", 97)
    monkeypatch.setattr(motion, "FK_BLOCK", 61)
    monkeypatch.setattr(solve, "IK_BLOCK", 29)
    write_bvh(tmp_path / "blocks.bvh", transfer(m, style, ck))
    assert m.n_frames > 10 * 97
    assert (tmp_path / "blocks.bvh").read_bytes() == (tmp_path / "one.bvh").read_bytes()
