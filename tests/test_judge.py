"""The judge: its input representation, that it learns style from real clips, and its cache
(reused when the training data is the same, rebuilt when it is not, kept in memory when unwritable)."""
from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
import pytest
import torch

from msxfer.bvh import read_bvh
from msxfer.data import Labelled, label_files
from msxfer.judge import (FORMAT, VERSION, Judge, JudgeConfig, JudgeError, clip_features, clip_windows,
                          fingerprint, judge_path, load_or_train, skeleton_height)
from msxfer.motion import Motion

STYLES = ("angry", "depressed")
SMALL = JudgeConfig(epochs=25)


@pytest.fixture(scope="module")
def subset(xia_dir):
    """Every third training file and every test file of two styles, read."""
    items = [it for it in label_files(xia_dir) if it.style in STYLES]
    train = [it for it in items if it.split == "train"][::3]
    test = [it for it in items if it.split == "test"]
    return train, [read_bvh(it.path) for it in train], test, [read_bvh(it.path) for it in test]


@pytest.fixture(scope="module")
def cached(subset, tmp_path_factory):
    """A judge trained once and cached beside a (pretend) checkpoint."""
    train, motions, _, _ = subset
    path = judge_path(tmp_path_factory.mktemp("ck") / "model.pt")
    judge, status = load_or_train(path, train, lambda: motions, SMALL, log=lambda m: None)
    return path, judge, status


def test_features_are_root_local_scaled_positions_and_velocities(subset):
    m = subset[1][0]
    x = clip_features(m, 30.0)
    n30 = int(np.floor((m.n_frames - 1) * m.frame_time * 30 + 1e-6)) + 1
    assert x.shape == (n30, 6 * 21)  # the root and the 20 Xia joints with a bone of their own
    pos = x[:, : 3 * 21].reshape(len(x), -1, 3)
    assert np.abs(pos[:, 0, [0, 2]]).max() < 1e-6  # root x/z removed
    assert 0.3 < pos[..., 1].max() < 1.5  # heights in units of the skeleton's height
    assert skeleton_height(m.skeleton) > 10  # Xia: about 24 file units


def test_short_clips_are_padded_to_one_window(subset):
    m = subset[1][0]
    short = m.copy(rotations=m.rotations[:40], translations=m.translations[:40])  # 10 frames at 30 fps
    x = clip_features(short, 30.0, 32)
    assert len(x) == 32
    assert clip_windows(x, 32, 8).shape == (1, x.shape[1], 32)


def test_judge_learns_style_from_real_clips(subset, cached):
    _, _, test, motions = subset
    _, judge, status = cached
    assert status == "trained"
    styles, contents = judge.predict(motions)
    acc = np.mean([p == it.style for p, it in zip(styles, test)])
    kept = np.mean([p == it.content for p, it in zip(contents, test)])
    assert acc >= 0.75, f"style accuracy {acc:.2f} on {len(test)} real test clips"
    assert kept >= 0.6, f"content accuracy {kept:.2f}"


def test_cache_is_reused_not_retrained(subset, cached):
    train, _, _, motions = subset
    path, judge, _ = cached

    def must_not_read():
        raise AssertionError("the judge was retrained although its cache is valid")

    again, status = load_or_train(path, train, must_not_read, SMALL, log=lambda m: None)
    assert status == "reused"
    assert again.fingerprint == judge.fingerprint
    a, _ = judge.logits(motions[:3])
    b, _ = again.logits(motions[:3])
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_cache_is_a_plain_versioned_dict(cached):
    path, judge, _ = cached
    p = torch.load(path, weights_only=True)
    assert p["format"] == FORMAT and p["version"] == VERSION
    assert p["fingerprint"] == judge.fingerprint
    assert "checkpoint" not in " ".join(p)  # nothing of the checkpoint: reusable by any model


def test_cache_is_rebuilt_when_the_data_changes(subset, cached, tmp_path):
    train, motions, _, _ = subset
    path, judge, _ = cached
    stale = tmp_path / path.name
    stale.write_bytes(path.read_bytes())
    fewer = train[:-1]
    assert fingerprint(fewer, SMALL) != judge.fingerprint
    calls = []
    tiny = replace(SMALL, epochs=1)
    _, status = load_or_train(stale, fewer, lambda: calls.append(1) or motions[:-1], tiny, log=lambda m: None)
    assert status == "trained" and calls == [1]
    relabelled = [replace(train[0], style=STYLES[1])] + train[1:]
    assert fingerprint(relabelled, SMALL) != judge.fingerprint
    assert fingerprint(train, replace(SMALL, seed=1)) != judge.fingerprint
    assert torch.load(stale, weights_only=True)["fingerprint"] == fingerprint(fewer, tiny)


def _few(subset, n: int = 3):
    """``n`` training items of each style and their motions."""
    train, motions = subset[0], subset[1]
    pick = [k for s in STYLES for k in [i for i, it in enumerate(train) if it.style == s][:n]]
    return [train[k] for k in pick], [motions[k] for k in pick]


def test_judge_cache_lives_in_the_user_cache_not_beside_the_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setenv("MSXFER_CACHE_DIR", str(tmp_path / "cache"))
    ck = tmp_path / "ckpts" / "model.pt"
    path = judge_path(ck)
    assert path.parent.parent == tmp_path / "cache" and path.parent.name == "judges"
    assert ck.parent not in path.parents
    assert judge_path(tmp_path / "other" / "model.pt") != path  # same stem, another checkpoint
    # one judge per training set: two datasets evaluated in turn do not evict each other
    a, b = [Labelled(tmp_path / f"{s}_01_000.bvh", s, "walk", None) for s in ("old", "proud")], \
        [Labelled(tmp_path / f"{s}_01_000.bvh", s, "walk", None) for s in ("old", "sexy")]
    assert judge_path(ck, a) != judge_path(ck, b) and path not in (judge_path(ck, a), judge_path(ck, b))
    assert judge_path(ck, a) == judge_path(ck, list(a))
    monkeypatch.delenv("MSXFER_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    if sys.platform.startswith("linux"):
        assert (tmp_path / "xdg" / "msxfer") in judge_path(ck).parents


def test_foreign_cache_file_is_stale(subset, tmp_path):
    items, motions = _few(subset)
    path = tmp_path / "model.judge.pt"
    path.write_bytes(b"not a judge")
    _, status = load_or_train(path, items, lambda: motions, replace(SMALL, epochs=1), log=lambda m: None)
    assert status == "trained"


def test_unwritable_cache_keeps_the_judge_in_memory(subset, tmp_path):
    items, motions = _few(subset)
    test_motions = subset[3]
    (tmp_path / "a-file").write_text("")  # a folder that cannot be made: its name is a file's
    path = tmp_path / "a-file" / "model.judge.pt"
    judge, status = load_or_train(path, items, lambda: motions, replace(SMALL, epochs=1), log=lambda m: None)
    assert status.startswith("trained (not cached")
    assert not path.exists()
    assert len(judge.predict(test_motions[:2])[0]) == 2


def test_judge_refuses_another_skeleton(cached, subset):
    _, judge, _ = cached
    m = subset[3][0]
    sk = m.skeleton
    other = Motion(replace(sk, names=tuple(n + "_x" for n in sk.names)), m.rotations, m.translations, m.frame_time)
    with pytest.raises(JudgeError, match="another skeleton"):
        judge.predict([other])


def test_judge_needs_two_styles(subset):
    train, motions, _, _ = subset
    one = [(it, m) for it, m in zip(train, motions) if it.style == STYLES[0]][:4]
    with pytest.raises(JudgeError, match="at least 2 styles"):
        load_or_train(None, [it for it, _ in one], lambda: [m for _, m in one], SMALL, log=lambda m: None)


def test_payload_round_trip(cached):
    _, judge, _ = cached
    back = Judge.from_payload(judge.to_payload())
    assert back.style_names == judge.style_names and back.content_names == judge.content_names
