"""The model's change carries no jitter: ``msxfer.smoothing`` and its use in the pipeline."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from msxfer import features as feat
from msxfer import pipeline as P
from msxfer import rotations as rot
from msxfer.bvh import read_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.evaluation.metrics import jerk
from msxfer.motion import skeleton_height, world_positions
from msxfer.smoothing import continuous, sample_rotations_cubic, smooth_rotations

WALK = Path(__file__).resolve().parents[1] / "examples" / "walk.bvh"


def _turning(n: int, rate: float = 0.05) -> np.ndarray:
    """``(n, 2, 4)``: a steady turn about Y (joint 0) and about a tilted axis (joint 1)."""
    a = rate * np.arange(n)
    axes = np.array([[0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    return np.stack([rot.from_axis_angle(axes[j], a) for j in range(2)], axis=1)


def test_smoothing_keeps_a_constant_rotation_and_either_sign():
    q = rot.normalize(np.random.default_rng(0).normal(size=(1, 3, 4))).repeat(20, axis=0)
    assert np.allclose(smooth_rotations(q, 1.0), q, atol=1e-15)
    flipped = q * np.where(np.arange(20) % 3 == 0, -1.0, 1.0)[:, None, None]  # the same rotations
    out = smooth_rotations(flipped, 1.0)
    assert np.allclose(np.abs(np.sum(out * q, axis=-1)), 1.0, atol=1e-12)
    assert np.array_equal(continuous(flipped) * np.sign(continuous(flipped)[:, :, :1]), q * np.sign(q[:, :, :1]))


def test_smoothing_removes_a_wobble_and_the_cubic_has_no_kink():
    q = _turning(60)
    wobble = rot.from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.05 * (-1.0) ** np.arange(60))
    noisy = rot.multiply(wobble[:, None], q)

    def angle(a, b):
        return 2 * np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1))
    assert angle(smooth_rotations(noisy, 1.0), q)[5:-5].max() < 0.3 * angle(noisy, q)[5:-5].max()
    # at the frames' own times the cubic gives the frames; between them a steady turn stays steady
    times = np.arange(60) * 0.1
    assert np.allclose(np.abs(np.sum(sample_rotations_cubic(q, 0.1, times) * q, -1)), 1.0, atol=1e-12)
    fine = sample_rotations_cubic(q, 0.1, np.arange(0.1, 5.8, 0.025))
    steps = angle(fine[1:], fine[:-1])
    assert np.ptp(steps) < 1e-3 * steps.mean()
    # a turn that speeds up: slerp's speed jumps at every frame (0 between), the cubic's grows evenly
    speeding = np.stack([rot.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.002 * np.arange(60) ** 2)], axis=1)
    for sample, smooth in ((sample_rotations_cubic, True), (feat.sample_rotations, False)):
        fine = sample(speeding, 0.1, np.arange(0.1, 5.8, 0.025))
        change = np.abs(np.diff(angle(fine[1:], fine[:-1])[:, 0]))
        assert (change.max() < 4 * np.median(change)) == smooth


def test_a_transfer_adds_little_jerk():
    """Unsmoothed and slerped, the change multiplied the walk's jerk by 6.4-7.8; smoothed over one
    model frame and resampled by the cubic, by about 2 (the model's change alone: the foot lock's
    own corrections, which a goal out of the styled leg's reach makes jerky, are not this test's)."""
    ck = load_checkpoint(None)
    walk = read_bvh(WALK)
    h = skeleton_height(walk.skeleton)
    base = jerk(world_positions(walk), walk.fps, h)
    for style in ("old", "childlike", "proud"):
        out = P.transfer(walk, P.style_from_bank(style, ck), ck, 1.0, foot_lock=False, check=False)
        assert jerk(world_positions(out), walk.fps, h) < 2.5 * base, style
