"""Features: Motion <-> network features, heading removal, resampling, the normaliser."""
from __future__ import annotations

import numpy as np
import pytest

import synthetic
from msxfer import features as feat
from msxfer import read_bvh
from msxfer import rotations as rot
from msxfer.motion import forward_kinematics, world_positions

LONG_BANDAI = "dataset-1_dance-short_normal_001.bvh"  # 1901 frames at 0.0333333 s


@pytest.fixture(scope="module")
def xia_test(xia_dir):
    files = synthetic.manifest_files(xia_dir, "aberman_split", "test")
    assert len(files) == 56
    return [(p, read_bvh(p)) for p in files]


@pytest.fixture(scope="module")
def bandai_walk(bandai_dir):
    return read_bvh(bandai_dir / "dataset-1_walk_active_001.bvh")


def _turned(motion, degrees: float):
    """The same motion turned about +Y at the top of the hierarchy (the whole take rotated)."""
    y = rot.yaw_quat(np.radians(degrees))
    r, t = motion.rotations.copy(), motion.translations.copy()
    r[:, 0] = rot.multiply(y, r[:, 0])
    t[:, 0] = rot.rotate(y, t[:, 0])
    return motion.copy(rotations=r, translations=t)


def _same_rotation(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """Quaternions ``(..., 4)`` equal up to sign."""
    return bool(np.all(np.abs(np.abs(np.sum(a * b, axis=-1)) - 1.0) < atol))


def test_features_round_trip_world_positions_on_every_xia_test_file(xia_test):
    worst = {}
    for path, m in xia_test:
        tj = feat.trajectory_joint(m.skeleton)
        x, _, h = feat.motion_to_features(m, tj)
        assert x.shape == (4 * m.skeleton.n_joints, m.n_frames)
        back = m.copy(rotations=feat.features_to_rotations(x, m.skeleton.parents, tj, h))
        worst[path.name] = np.abs(world_positions(back) - world_positions(m)).max()
    bad = {k: v for k, v in worst.items() if not v < 1e-4}
    assert not bad, f"world positions differ after features -> rotations: {bad}"


@pytest.mark.parametrize("which", ["xia", "bandai", "bandai_tilted_root"])
def test_remove_and_apply_heading_invert_each_other(which, xia_test, bandai_walk):
    m = xia_test[0][1] if which == "xia" else bandai_walk
    if which == "bandai_tilted_root":
        # a rotation on joint_Root above the trajectory joint exercises the parent chain
        tilt = rot.euler_to_quat(np.radians([[20.0, 35.0, -10.0]]), "ZXY")
        r = m.rotations.copy()
        r[:, 0] = tilt
        m = m.copy(rotations=r)
    tj = feat.trajectory_joint(m.skeleton)
    parents = m.skeleton.parents
    removed, h = feat.remove_heading(m.rotations, parents, tj)
    assert np.abs(h[:, [1, 3]]).max() < 1e-12, "the heading must be a pure rotation about +Y"
    assert np.abs(rot.yaw_angle(h)).max() > 0.1, "test data must actually have a heading to remove"
    world, _ = forward_kinematics(m.copy(rotations=removed))
    assert np.abs(rot.yaw_angle(world[:, tj])).max() < 1e-9
    # only the trajectory joint changes
    others = [j for j in range(m.skeleton.n_joints) if j != tj]
    assert np.array_equal(removed[:, others], m.rotations[:, others])
    back = feat.apply_heading(removed, parents, tj, h)
    assert _same_rotation(back, m.rotations, 1e-10)


def test_heading_frame_invariance_xia(xia_test):
    m = feat.resample(xia_test[0][1], 30.0)
    tj = feat.trajectory_joint(m.skeleton)
    x, r, _ = feat.motion_to_features(m, tj)
    x2, r2, _ = feat.motion_to_features(_turned(m, 90.0), tj)
    assert np.abs(x - x2).max() < 1e-6
    assert np.abs(r - r2).max() < 1e-6


def test_heading_frame_invariance_synthetic_north_vs_east():
    north = synthetic.channel_values("calm", 90, 30.0, heading_deg=0.0)
    east = synthetic.channel_values("calm", 90, 30.0, heading_deg=90.0)
    from msxfer.bvh import parse_bvh

    a = parse_bvh(synthetic.bvh_text(north))
    b = parse_bvh(synthetic.bvh_text(east))
    xa, ra, _ = feat.motion_to_features(a, 0)
    xb, rb, _ = feat.motion_to_features(b, 0)
    # the files differ (position columns, root yaw), the features do not
    assert np.abs(a.translations[:, 0] - b.translations[:, 0]).max() > 10
    assert np.abs(xa - xb).max() < 1e-6
    assert np.abs(ra - rb).max() < 1e-6
    # planar velocity is forward (+Z of the heading frame; the sway tilts the heading a little):
    # 120 cm/s = 4 cm per 30 fps frame
    assert np.allclose(ra[1], 4.0, atol=1e-2) and np.allclose(ra[0], 0.0, atol=1e-2)


def test_heading_frame_invariance_bandai_turned_at_top_root(bandai_walk):
    m = bandai_walk
    tj = feat.trajectory_joint(m.skeleton)
    x, r, _ = feat.motion_to_features(m, tj)
    x2, r2, _ = feat.motion_to_features(_turned(m, 90.0), tj)
    assert np.abs(r - r2).max() < 1e-6
    assert np.abs(x - x2).max() < 1e-6


def test_heading_frame_invariance_bandai_turned_at_hips(bandai_walk):
    """The way a Bandai take faces another way in the data itself: yaw on Hips, joint_Root still."""
    m = bandai_walk
    y = rot.yaw_quat(np.radians(90.0))
    r, t = m.rotations.copy(), m.translations.copy()
    r[:, 1] = rot.multiply(y, r[:, 1])
    t[:, 1] = rot.rotate(y, t[:, 1])
    x, rr, _ = feat.motion_to_features(m, 1)
    x2, rr2, _ = feat.motion_to_features(m.copy(rotations=r, translations=t), 1)
    assert np.abs(x - x2).max() < 1e-6
    assert np.abs(rr - rr2).max() < 1e-6


def test_resample_to_30_and_back_is_close(xia_test):
    m = xia_test[0][1]
    assert abs(m.fps - 120) < 0.1
    m30 = feat.resample(m, 30.0)
    assert m30.frame_time == pytest.approx(1 / 30)
    assert m30.n_frames == pytest.approx(m.n_frames / 4, abs=1.01)
    times = np.arange(m.n_frames) * m.frame_time
    keep = times <= (m30.n_frames - 1) * m30.frame_time + 1e-9  # the 30 fps grid ends before the file
    assert keep.sum() >= m.n_frames - 4
    r, t = feat.sample_at(m30, times[keep])
    back = m.copy(rotations=r, translations=t)
    err = np.linalg.norm(world_positions(back) - world_positions(m)[keep], axis=-1)
    height = np.ptp(world_positions(m)[..., 1])
    assert err.mean() < 2e-3 * height
    assert err.max() < 5e-2 * height
    assert np.abs(np.linalg.norm(r, axis=-1) - 1).max() < 1e-12


def test_resample_of_smooth_motion_round_trips_tightly(tmp_path):
    m = read_bvh(synthetic.write_clip(tmp_path / "a.bvh", "calm", 481, 120.0))
    m30 = feat.resample(m, 30.0)
    assert m30.n_frames == 121  # 4 s exactly: the grids end together
    r, t = feat.sample_at(m30, np.arange(m.n_frames) * m.frame_time)
    err = np.abs(world_positions(m.copy(rotations=r, translations=t)) - world_positions(m)).max()
    assert err < 0.2  # cm, on a 1 Hz gait sampled at 30 fps
    # exact at shared sample times
    assert _same_rotation(m30.rotations, m.rotations[::4][: m30.n_frames], 1e-9)


@pytest.mark.parametrize("frames", [2, 128, 999])
def test_resample_keeps_last_frame_of_0_0333333_files(tmp_path, frames):
    m = read_bvh(synthetic.write_clip(tmp_path / "b.bvh", "calm", frames, 30.0, frame_time_text="0.0333333"))
    assert m.frame_time == 0.0333333
    out = feat.resample(m, 30.0)
    assert out.n_frames == frames
    assert _same_rotation(out.rotations[-1], m.rotations[-1], 1e-6)


@pytest.mark.parametrize("frames", [1901, 6000])
def test_resample_keeps_last_frame_of_long_0_0333333_files(tmp_path, frames):
    m = read_bvh(synthetic.write_clip(tmp_path / "c.bvh", "calm", frames, 30.0, frame_time_text="0.0333333"))
    assert feat.resample(m, 30.0).n_frames == frames


def test_resample_keeps_last_frame_of_long_bandai_take(bandai_dir):
    m = read_bvh(bandai_dir / LONG_BANDAI)
    assert m.n_frames == 1901
    assert feat.resample(m, 30.0).n_frames == 1901


def test_normaliser_constant_channels_and_inverse():
    rng = np.random.default_rng(0)
    data = rng.normal(2.0, 3.0, size=(5, 6, 40))
    data[:, 1] = 0.7  # never moves
    data[:, 4] = 1.0 + 1e-7 * rng.normal(size=(5, 40))  # moves by float noise only
    n = feat.Normaliser.fit(data)
    assert np.all(np.isfinite(n.mean)) and np.all(np.isfinite(n.std))
    assert n.std[1] == 1.0 and n.std[4] == 1.0
    y = n.transform(data)
    assert np.all(np.isfinite(y))
    assert np.abs(y[:, [1, 4]]).max() < 1e-5  # centred, not amplified
    moving = [0, 2, 3, 5]
    assert np.allclose(y[:, moving].mean(axis=(0, 2)), 0, atol=1e-12)
    assert np.allclose(y[:, moving].std(axis=(0, 2)), 1, atol=1e-12)
    np.testing.assert_allclose(n.inverse(y), data, rtol=0, atol=1e-12)
    again = feat.Normaliser.from_dict(n.to_dict())
    assert np.array_equal(again.mean, n.mean) and np.array_equal(again.std, n.std)


def test_quaternion_sign_continuity_over_time(xia_test):
    for path, m in xia_test[:: 7]:
        x, _, _ = feat.motion_to_features(feat.resample(m, 30.0), 0)
        q = x.T.reshape(x.shape[1], -1, 4)
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        assert dots.min() >= 0, f"{path.name}: sign flip in x"


def test_quaternion_sign_continuity_through_two_full_turns(tmp_path):
    m = read_bvh(synthetic.write_clip(tmp_path / "s.bvh", "calm", 120, 30.0, spin_joint="LeftArm"))
    raw = m.rotations[:, m.skeleton.index("LeftArm")]
    assert np.sum(raw[1:] * raw[:-1], axis=-1).min() < 0, "the file's quaternions must flip sign somewhere"
    x, _, _ = feat.motion_to_features(m, 0)
    q = x.T.reshape(m.n_frames, -1, 4)
    assert np.sum(q[1:] * q[:-1], axis=-1).min() >= 0


def test_trajectory_joint(xia_test, bandai_walk, tmp_path):
    assert feat.trajectory_joint(xia_test[0][1].skeleton) == 0
    assert bandai_walk.skeleton.names[1] == "Hips"
    assert feat.trajectory_joint(bandai_walk.skeleton) == 1
    assert feat.trajectory_joint(read_bvh(synthetic.write_clip(tmp_path / "t.bvh")).skeleton) == 0
