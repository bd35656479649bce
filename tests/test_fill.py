"""``rig.fill``: the checkpoint's joints without a role (Xia's fingers), which a file from another
skeleton cannot give, predicted from the rest of the pose for the model, whatever the file."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from msxfer.bvh import read_bvh
from msxfer.checkpoint import load_checkpoint, save_checkpoint
from msxfer.pipeline import prepare, style_from_motions
from msxfer.rig.fill import RoleFill, fit_fill
from msxfer.rig.reexpress import reexpress


@pytest.fixture(scope="module")
def ck():
    return load_checkpoint("xia")  # the per-frame reading reads no finger, so ``xia-any-rig`` has no fill


@pytest.fixture(scope="module")
def no_fill(ck):
    c = copy.copy(ck)
    c.fill = None
    return c


def test_fit_recovers_a_linear_relation_and_skips_constant_channels():
    rng = np.random.default_rng(0)
    xn = rng.normal(size=(40, 12, 16))  # 3 joints of 4 channels; joint 2 has no role
    xn[:, 8] = 0.5 * xn[:, 0] - 2.0 * xn[:, 5] + 0.3 + 1e-3 * rng.normal(size=(40, 16))
    constant = np.zeros(12, dtype=bool)
    constant[[3, 9]] = True  # an input and an output that never move in training
    xn[:, [3, 9]] = 0.0
    fill = fit_fill(xn, np.array([2]), constant)
    assert fill.outputs.tolist() == [8, 10, 11] and fill.inputs.tolist() == [0, 1, 2, 4, 5, 6, 7]
    w = dict(zip(fill.inputs.tolist(), fill.weight[0]))
    assert w[0] == pytest.approx(0.5, abs=1e-2) and w[5] == pytest.approx(-2.0, abs=1e-2)
    assert fill.bias[0] == pytest.approx(0.3, abs=1e-2)
    new = rng.normal(size=(12, 5))
    out = fill.apply(new)
    assert np.allclose(out[8], 0.5 * new[0] - 2.0 * new[5] + 0.3, atol=2e-2)
    untouched = [c for c in range(12) if c not in (8, 10, 11)]
    assert np.array_equal(out[untouched], new[untouched])
    assert fit_fill(xn, np.array([], dtype=np.int64), constant) is None  # nothing without a role


def test_the_shipped_checkpoints_carry_a_fill_that_survives_saving(ck, tmp_path):
    for name in ("xia", "xia-unseen-strutting"):
        fill = load_checkpoint(name).fill
        assert isinstance(fill, RoleFill) and len(fill.outputs) and len(fill.inputs)
        fingers = {ck.skeleton.names[c // 4] for c in fill.outputs}
        assert fingers <= {"LeftFingerBase", "RightFingerBase", "LeftHandIndex1", "RightHandIndex1", "LThumb", "RThumb"}
    save_checkpoint(ck, tmp_path / "again.pt")
    again = load_checkpoint(tmp_path / "again.pt").fill
    assert np.array_equal(again.weight, ck.fill.weight) and np.array_equal(again.outputs, ck.fill.outputs)


def test_every_file_reads_its_fingers_as_the_body_predicts_them(xia_dir, ck, no_fill):
    """The model reads the joints without a role as the rest of the pose predicts them, on the
    checkpoint's own skeleton as on any other: only those channels differ from the file's own, and a
    Xia clip re-expressed with other names, an A-pose and centimetres (no fingers to give) reads the
    same as the clip itself, to float32 rounding (measured 2.6e-5 at most; without the fill the
    fingers differ by 0.1-0.4 on average)."""
    rows = ck.fill.outputs
    for name in ("old_01_000.bvh", "angry_13_000.bvh", "proud_05_000.bvh"):
        walk = read_bvh(xia_dir / name)
        own, raw = prepare(walk, ck, "own").x.numpy(), prepare(walk, no_fill, "own").x.numpy()
        others = np.setdiff1d(np.arange(own.shape[0]), rows)
        assert np.array_equal(own[others], raw[others])  # only those channels change
        assert np.abs(own[rows] - raw[rows]).mean() > 0.05  # and they do change (measured 0.10-0.38)
        assert np.allclose(own, ck.fill.apply(raw.astype(float)), atol=1e-5)
        f = reexpress(walk, names="mixamo", axes="apose", scale=7.0)
        filled, mean = prepare(f, ck, "f").x.numpy(), prepare(f, no_fill, "f").x.numpy()
        assert np.abs(filled - own).max() < 1e-4, name
        assert np.abs(mean[rows] - raw[rows]).mean() > 0.05  # what the fill takes away


def test_style_clips_from_another_skeleton_give_their_own_statistics(xia_dir, ck, no_fill):
    """The style clips' latent statistics are what moved most on another skeleton (up to 10 std in a
    few channels): with every file's fingers read as the body predicts them, a clip re-expressed in
    3ds Max Biped names, Z-up and inches gives the clip's own statistics (measured: a mean gap of
    9e-6 per channel, against 0.11 without the fill)."""
    gaps = {"fill": 0.0, "mean": 0.0}
    names = ("old_01_000.bvh", "angry_13_000.bvh", "proud_05_000.bvh", "neutral_01_000.bvh")
    for name in names:
        clip = read_bvh(xia_dir / name)
        foreign = reexpress(clip, names="biped", up="Z", scale=2.54)
        for label, c in (("fill", ck), ("mean", no_fill)):
            own = style_from_motions([(clip, "own")], c)
            gaps[label] += float(np.abs(style_from_motions([(foreign, "f")], c).mean - own.mean).mean()) / len(names)
    assert gaps["fill"] < 1e-3 and gaps["mean"] > 0.05, gaps
