"""Preprocessing: labelled BVH folders -> clip datasets with labels, splits and a normaliser."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import synthetic
from msxfer import features as feat
from msxfer import read_bvh
from msxfer.data import (HELDOUT, TEST, TRAIN, VALIDATION, ClipDataset, DataError, assign_splits, label_files,
                         pad_reflect, preprocess, windows)


@pytest.fixture(scope="module")
def xia_ds(xia_dir):
    return preprocess([xia_dir], progress=False)


@pytest.fixture(scope="module")
def xia_split(xia_dir):
    return synthetic.manifest_column(xia_dir, "aberman_split")


def _clip_files(ds: ClipDataset, code: int) -> set[str]:
    return {Path(ds.files[k]).name for k in np.unique(ds.clip_file[ds.split == code])}


def test_xia_uses_the_manifest_split(xia_ds, xia_split):
    assert sorted(Path(f).name for f in xia_ds.files) == sorted(xia_split)
    train_files = {f for f, s in xia_split.items() if s == "train"}
    test_files = {f for f, s in xia_split.items() if s == "test"}
    assert (len(train_files), len(test_files)) == (516, 56)
    skipped = set(xia_ds.meta["skipped_short"])
    # every clip sits in its file's manifest split (validation carved from train); files without
    # clips are the too-short ones
    assert (_clip_files(xia_ds, TRAIN) | _clip_files(xia_ds, VALIDATION) | (train_files & skipped)) == train_files
    assert _clip_files(xia_ds, TEST) | (test_files & skipped) == test_files
    assert not _clip_files(xia_ds, TRAIN) & test_files
    assert not (xia_ds.split == HELDOUT).any()


def test_xia_clip_counts_styles_and_labels(xia_ds, xia_dir):
    n_train = int((xia_ds.split == TRAIN).sum())
    assert 850 <= n_train <= 1450
    assert xia_ds.x.shape[1:] == (124, 32) and xia_ds.r.shape[1:] == (4, 32)
    assert xia_ds.style_names == sorted(set(synthetic.manifest_column(xia_dir, "style").values()))
    assert len(xia_ds.style_names) == 8
    style_of = synthetic.manifest_column(xia_dir, "style")
    for k in np.unique(xia_ds.clip_file):
        styles = set(xia_ds.style[xia_ds.clip_file == k].tolist())
        assert [xia_ds.style_names[s] for s in styles] == [style_of[Path(xia_ds.files[k]).name]]
    assert xia_ds.meta["tj"] == 0 and xia_ds.meta["fps"] == 30.0


def test_validation_split_is_whole_training_files_of_every_style_and_action(xia_ds, xia_dir, xia_split):
    val = _clip_files(xia_ds, VALIDATION)
    assert set(xia_ds.meta["validation_files"]) >= val and 40 <= len(xia_ds.meta["validation_files"]) <= 70
    assert all(xia_split[f] == "train" for f in xia_ds.meta["validation_files"])  # carved from train
    assert not val & (_clip_files(xia_ds, TRAIN) | _clip_files(xia_ds, TEST))  # whole files
    style_of, content_of = (synthetic.manifest_column(xia_dir, c) for c in ("style", "content"))
    assert {style_of[f] for f in val} == set(style_of.values())
    assert {content_of[f] for f in val} == set(content_of.values())
    # training keeps every (style, action) cell it had
    train_cells = {(style_of[f], content_of[f]) for f, s in xia_split.items() if s == "train"}
    assert {(style_of[f], content_of[f]) for f in _clip_files(xia_ds, TRAIN)} == train_cells


def test_validation_split_is_deterministic_and_independent_of_file_order(xia_dir):
    items = label_files(xia_dir)
    first = dict(zip((it.path.name for it in items), assign_splits(items)))
    backwards = items[::-1]
    again = dict(zip((it.path.name for it in backwards), assign_splits(backwards)))
    assert first == again and "validation" in first.values()


def test_xia_normaliser_is_fitted_on_train_only(xia_ds):
    train = xia_ds.split == TRAIN
    manual = feat.Normaliser.fit(xia_ds.x[train])
    np.testing.assert_allclose(xia_ds.x_norm.mean, manual.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(xia_ds.x_norm.std, manual.std, rtol=0, atol=1e-12)
    manual_r = feat.Normaliser.fit(xia_ds.r[train])
    np.testing.assert_allclose(xia_ds.r_norm.mean, manual_r.mean, rtol=0, atol=1e-12)
    # the check can tell: a fit on all clips is measurably different
    everything = feat.Normaliser.fit(xia_ds.x)
    assert np.abs(everything.mean - manual.mean).max() > 1e-5
    # the head/hand/thumb channels that never move keep scale 1 and give no NaN
    assert np.all(np.isfinite(xia_ds.x_norm.transform(xia_ds.x)))
    assert (xia_ds.x_norm.std == 1.0).sum() >= 20


def test_holdout_style_leaves_no_strutting_clip_in_train(xia_dir, xia_ds):
    ds = preprocess([xia_dir], holdout_styles=("strutting",), progress=False)
    s = ds.style_names.index("strutting")
    assert not ((ds.style == s) & (ds.split == TRAIN)).any()
    assert ((ds.style == s) & (ds.split == HELDOUT)).any()
    assert ((ds.style == s) & (ds.split == TEST)).sum() == ((xia_ds.style == s) & (xia_ds.split == TEST)).sum()
    manual = feat.Normaliser.fit(ds.x[ds.split == TRAIN])
    np.testing.assert_allclose(ds.x_norm.mean, manual.mean, rtol=0, atol=1e-12)
    assert ds.meta["holdout_styles"] == ["strutting"]
    assert ds.meta["fingerprint"] != xia_ds.meta["fingerprint"]
    # the validation files do not depend on the holdout (strutting's among them)
    assert ds.meta["validation_files"] == xia_ds.meta["validation_files"]
    assert _clip_files(ds, VALIDATION) == _clip_files(xia_ds, VALIDATION)


def test_holdout_content_leaves_no_kick_in_train(xia_dir, xia_ds):
    ds = preprocess([xia_dir], holdout_contents=("kick",), progress=False)
    k = ds.content_names.index("kick")
    assert not ((ds.content == k) & (ds.split == TRAIN)).any()
    assert ((ds.content == k) & (ds.split == HELDOUT)).any()
    # the other actions train as before; validation and test files are what they were
    assert ((ds.content != k) & (ds.split == TRAIN)).sum() == ((xia_ds.content != k) & (xia_ds.split == TRAIN)).sum()
    assert _clip_files(ds, VALIDATION) == _clip_files(xia_ds, VALIDATION)
    assert ((ds.content == k) & (ds.split == TEST)).sum() == ((xia_ds.content == k) & (xia_ds.split == TEST)).sum()
    assert ds.meta["holdout_contents"] == ["kick"]
    assert ds.meta["fingerprint"] != xia_ds.meta["fingerprint"]
    with pytest.raises(DataError, match="--holdout-content dance: not an action"):
        preprocess([xia_dir], holdout_contents=("dance",), progress=False)


def test_bandai_labels_from_its_manifest(bandai_dir):
    ds = preprocess([bandai_dir], progress=False)
    # the manifest also lists a take that is absent from the snapshot (over 4 MiB)
    style_of = {f: s for f, s in synthetic.manifest_column(bandai_dir, "style").items()
                if (bandai_dir / f).is_file()}
    assert sorted(Path(f).name for f in ds.files) == sorted(style_of) and len(style_of) == 174
    assert ds.style_names == sorted(set(style_of.values())) and len(ds.style_names) == 15
    for k in np.unique(ds.clip_file):
        assert {ds.style_names[s] for s in ds.style[ds.clip_file == k]} == {style_of[Path(ds.files[k]).name]}
    assert ds.skeleton.n_joints == 22 and ds.skeleton.names[0] == "joint_Root"
    assert ds.meta["tj"] == 1
    assert (ds.split == TRAIN).any() and (ds.split == TEST).any()


def test_labels_from_a_file_name_pattern(tmp_path):
    paths = synthetic.write_dataset(tmp_path, name="take-{style}-{content:02d}-{take}.bvh")
    assert not (tmp_path / "MANIFEST.tsv").exists()
    ds = preprocess([tmp_path], pattern=r"take-(?P<style>[a-z]+)-(?P<content>\d+)-", progress=False)
    assert ds.style_names == sorted(synthetic.STYLES)
    assert ds.content_names == ["01", "02"]
    assert len(ds.files) == len(paths)
    for k, f in enumerate(ds.files):
        style, content = Path(f).name.split("-")[1:3]
        assert {ds.style_names[s] for s in ds.style[ds.clip_file == k]} == {style}
        assert {ds.content_names[c] for c in ds.content[ds.clip_file == k]} == {content}


def test_default_pattern_without_manifest(tmp_path):
    synthetic.write_dataset(tmp_path)
    ds = preprocess([tmp_path], progress=False)
    assert ds.style_names == sorted(synthetic.STYLES)
    assert (ds.split == TRAIN).any()


def test_pattern_that_does_not_match_names_the_file(tmp_path):
    synthetic.write_dataset(tmp_path)
    synthetic.write_clip(tmp_path / "Recording 7.bvh")
    with pytest.raises(DataError, match="Recording 7.bvh"):
        preprocess([tmp_path], progress=False)


def test_mixed_skeletons_are_refused_naming_the_odd_file(tmp_path):
    synthetic.write_dataset(tmp_path)
    (tmp_path / "wild_09_000.bvh").write_text(synthetic.other_skeleton_text())
    with pytest.raises(DataError, match="mixed skeletons") as e:
        preprocess([tmp_path], progress=False)
    assert "wild_09_000.bvh" in str(e.value)
    assert "1 file(s)" in str(e.value)


def test_mixed_skeletons_odd_file_sorting_first(tmp_path):
    synthetic.write_dataset(tmp_path)
    (tmp_path / "aaa_09_000.bvh").write_text(synthetic.other_skeleton_text())
    with pytest.raises(DataError, match="mixed skeletons") as e:
        preprocess([tmp_path], progress=False)
    assert "1 file(s)" in str(e.value) and "aaa_09_000.bvh" in str(e.value)


def test_unknown_holdout_style_lists_the_styles(tmp_path):
    synthetic.write_dataset(tmp_path)
    with pytest.raises(DataError, match="calm, stiff, wild"):
        preprocess([tmp_path], holdout_styles=("strutting",), progress=False)


def test_clip_dataset_save_load_round_trip(xia_ds, tmp_path):
    path = tmp_path / "xia.npz"
    xia_ds.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["xia.npz"], "no temporary file may be left"
    back = ClipDataset.load(path)
    assert back.x.dtype == np.float32 and np.array_equal(back.x, xia_ds.x.astype(np.float32))
    assert np.array_equal(back.r, xia_ds.r.astype(np.float32))
    for k in ("style", "content", "clip_file", "split"):
        assert np.array_equal(getattr(back, k), getattr(xia_ds, k)), k
    assert back.files == xia_ds.files and back.style_names == xia_ds.style_names
    assert back.content_names == xia_ds.content_names and back.meta == xia_ds.meta
    assert back.skeleton.names == xia_ds.skeleton.names and back.skeleton.channels == xia_ds.skeleton.channels
    assert np.array_equal(back.skeleton.parents, xia_ds.skeleton.parents)
    assert np.array_equal(back.skeleton.offsets, xia_ds.skeleton.offsets)
    for n in ("x_norm", "r_norm"):
        assert np.array_equal(getattr(back, n).mean, getattr(xia_ds, n).mean)
        assert np.array_equal(getattr(back, n).std, getattr(xia_ds, n).std)


def test_load_of_a_file_that_is_not_a_dataset(tmp_path):
    bad = tmp_path / "notes.npz"
    bad.write_text("hello")
    with pytest.raises(DataError, match="notes.npz"):
        ClipDataset.load(bad)


@pytest.mark.parametrize("length", [32, 64])
def test_pad_reflect_keeps_per_channel_statistics(xia_dir, length):
    m = feat.resample(read_bvh(xia_dir / "angry_01_000.bvh"), 30.0)
    short = m.copy(rotations=m.rotations[:20], translations=m.translations[:20])
    padded = pad_reflect(short, length)
    assert padded.n_frames == length
    assert np.array_equal(padded.rotations[:20], short.rotations)
    x, _, _ = feat.motion_to_features(short, 0)
    xp, _, _ = feat.motion_to_features(padded, 0)
    moving = x.std(axis=1) > 1e-3
    assert moving.sum() > 30
    assert np.all(np.abs(xp.mean(axis=1) - x.mean(axis=1)) < 0.35 * x.std(axis=1) + 1e-6)
    ratio = xp.std(axis=1)[moving] / x.std(axis=1)[moving]
    assert ratio.min() > 0.8 and ratio.max() < 1.2


def test_windows_end_flush_with_the_clip():
    assert windows(31, 32, 8) == []
    assert windows(32, 32, 8) == [0]
    assert windows(40, 32, 8) == [0, 8]
    assert windows(45, 32, 8) == [0, 8, 13]


def test_reading_by_motion_frames_is_stored_and_read_back(xia_dir, tmp_path):
    """``preprocess(reading="motion")``: the training clips' motion frames go into the dataset (and its
    fingerprint), every chain joint has one, and a checkpoint keeps them through saving; the rest
    pose's reading stores none, and the default is the per-frame reading."""
    import shutil

    from msxfer.rig import find_roles
    from msxfer.rig.motion_frames import PerFrame, frames_from_payload

    for style in ("old", "proud", "angry", "neutral"):
        for f in sorted(xia_dir.glob(f"{style}_0[12]_00[01].bvh")):
            shutil.copy(f, tmp_path / f.name)
    motion = preprocess([tmp_path], test_fraction=0.25, progress=False, reading="motion")
    rest = preprocess([tmp_path], test_fraction=0.25, progress=False, reading="rest")
    assert rest.meta["motion_frames"] is None
    default = preprocess([tmp_path], test_fraction=0.25, progress=False)
    assert isinstance(frames_from_payload(default.meta["motion_frames"]), PerFrame)
    frames = frames_from_payload(motion.meta["motion_frames"])
    roles = find_roles(motion.skeleton)
    assert set(frames) == roles.mapped()
    assert all(np.allclose(np.linalg.norm(f, axis=-1), 1.0) for f in frames.values())
    assert motion.meta["fingerprint"] != rest.meta["fingerprint"]
    assert not np.allclose(motion.x, rest.x)  # the clips themselves are read through the frames
    motion.save(tmp_path / "m.npz")
    again = frames_from_payload(ClipDataset.load(tmp_path / "m.npz").meta["motion_frames"])
    assert all(np.array_equal(again[j], frames[j]) for j in frames)
