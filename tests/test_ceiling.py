"""The invariants' ceiling: time warping matches what it should, and an oracle output keeps the
content's frames, root path and heading while taking the style clip's poses."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from msxfer import features as feat
from msxfer import read_bvh
from msxfer.alignment import dtw_match
from msxfer.evaluation import ceiling as C
from msxfer.evaluation.dataset import Clip
from msxfer.motion import world_positions


def test_dtw_matches_a_sequence_to_itself_and_to_its_slowed_copy():
    t = np.linspace(0, 4 * np.pi, 60)
    a = np.stack([np.sin(t), np.cos(0.5 * t)], 1)
    np.testing.assert_allclose(dtw_match(a, a)[0], np.arange(60))
    slow = np.repeat(a, 2, axis=0)  # every frame twice: frame i is slow's 2i and 2i + 1
    m = dtw_match(a, slow)[0]
    np.testing.assert_allclose(m, 2 * np.arange(60) + 0.5)
    # the check can tell: a reversed sequence is not matched as the identity
    assert not np.allclose(dtw_match(a, a[::-1])[0], np.arange(60))


def test_oracle_of_a_clip_onto_itself_is_the_clip(xia_dir):
    m = read_bvh(next(xia_dir.glob("angry_01_*.bvh")))
    out = C.oracle(m, m)
    assert out.n_frames == m.n_frames and out.frame_time == m.frame_time
    assert np.abs(world_positions(out) - world_positions(m)).max() < 1e-6 * m.skeleton.offsets.std() + 1e-6


def test_oracle_keeps_the_contents_frames_path_and_heading_and_takes_the_styles_pose(xia_dir):
    content = read_bvh(next(xia_dir.glob("angry_01_*.bvh")))
    style = read_bvh(next(xia_dir.glob("depressed_01_*.bvh")))
    out = C.oracle(content, style)
    assert out.n_frames == content.n_frames and out.frame_time == content.frame_time
    np.testing.assert_array_equal(out.translations, content.translations)
    sk = content.skeleton
    tj = feat.trajectory_joint(sk)
    _, h_out = feat.remove_heading(out.rotations, sk.parents, tj)
    _, h_c = feat.remove_heading(content.rotations, sk.parents, tj)
    assert np.abs(np.abs((h_out * h_c).sum(-1)) - 1).max() < 1e-9  # the same heading, frame by frame
    # the body's pose is the style clip's (a depressed walk's head hangs), not the content's
    head = sk.names.index("Head")
    drop = lambda m: (world_positions(m)[:, head, 1] - m.translations[:, 0, 1]).mean()  # noqa: E731
    assert abs(drop(out) - drop(style)) < 0.3 * abs(drop(content) - drop(style))


def test_pairs_take_another_clip_of_the_style_with_the_contents_action():
    mk = lambda n, s, c, t=10: Clip(n, s, c, n, SimpleNamespace(n_frames=t))  # noqa: E731
    clips = [mk("a", "angry", "walk"), mk("b", "old", "walk"), mk("c", "old", "run"), mk("d", "angry", "run"),
             mk("e", "old", "run", 20), mk("f", "sexy", "jump")]
    got = {(clips[i].name, s, clips[j].name) for i, s, j in C.pairs(clips)}
    # the longest candidate (e over c); a style without the action (sexy walk) has no pair
    assert got == {("a", "old", "b"), ("b", "angry", "a"), ("c", "angry", "d"), ("d", "old", "e"),
                   ("c", "old", "e"), ("e", "old", "c"), ("e", "angry", "d")}
