"""msxfer.rotations: property tests against textbook rotation maths (tests/bvh_fixtures.py)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvh_fixtures import ORDERS, euler_matrix, quat_matrix
from msxfer import rotations as rot

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(finite, finite, finite, finite).filter(
    lambda q: 1e-3 < np.linalg.norm(q)).map(lambda q: np.array(q) / np.linalg.norm(q))
quat_batches = st.lists(quats, min_size=1, max_size=8).map(np.array)
angle = st.floats(-4 * np.pi, 4 * np.pi, allow_nan=False)
# middle angles at, next to and away from gimbal lock
middle = st.one_of(
    st.floats(-np.pi / 2, np.pi / 2),
    st.sampled_from([np.pi / 2, -np.pi / 2]),
    st.sampled_from([1e-7, 1e-9, 1e-12, np.radians(1e-7)]).flatmap(
        lambda d: st.sampled_from([np.pi / 2 - d, -np.pi / 2 + d, np.pi / 2 + d, -np.pi / 2 - d])),
    st.floats(-3 * np.pi, 3 * np.pi))
eulers = st.lists(st.tuples(angle, middle, angle), min_size=1, max_size=8).map(np.array)


def _same_rotation(a: np.ndarray, b: np.ndarray, tol: float) -> None:
    """a == b or a == -b, per quaternion."""
    d = np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))
    assert d.max() < tol, d.max()


def _mat(q: np.ndarray) -> np.ndarray:
    return np.array([quat_matrix(x) for x in np.reshape(q, (-1, 4))])


# ----------------------------------------------------------------------- basics


def test_identity_and_axis_quaternions():
    assert np.array_equal(rot.normalize(np.zeros((2, 4))), [[1, 0, 0, 0]] * 2)
    q = rot.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    assert np.allclose(rot.rotate(q, np.array([1.0, 0.0, 0.0])), [0, 1, 0])
    assert np.allclose(rot.to_matrix(q), [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="Euler order"):
        rot.euler_to_quat(np.zeros(3), "XXY")


@SETTINGS
@given(quat_batches, quat_batches, st.tuples(finite, finite, finite))
def test_multiply_rotate_and_matrix_agree(a, b, v):
    n = min(len(a), len(b))
    a, b, v = a[:n], b[:n], np.array(v)
    ab = rot.multiply(a, b)
    assert np.allclose(_mat(ab), _mat(a) @ _mat(b), atol=1e-12)  # apply b, then a
    assert np.allclose(rot.rotate(a, v), _mat(a) @ v, atol=1e-12)
    assert np.allclose(rot.to_matrix(a), _mat(a), atol=1e-12)
    assert np.allclose(rot.multiply(a, rot.conjugate(a)), [1, 0, 0, 0], atol=1e-12)


@SETTINGS
@given(quat_batches)
def test_quat_matrix_quat(q):
    back = rot.from_matrix(rot.to_matrix(q))
    assert (back[:, 0] >= 0).all()
    _same_rotation(back, q, 1e-12)


@SETTINGS
@given(quat_batches)
def test_double_cover(q):
    assert np.allclose(rot.to_matrix(q), rot.to_matrix(-q), atol=1e-15)
    for order in ORDERS:
        e1, e2 = rot.quat_to_euler(q, order), rot.quat_to_euler(-q, order)
        assert np.allclose(_mat(rot.euler_to_quat(e1, order)), _mat(rot.euler_to_quat(e2, order)),
                           atol=1e-12)
        assert np.abs(e1 - e2).max() < 1e-9


# ------------------------------------------------------------------------ Euler


@SETTINGS
@given(eulers)
def test_euler_to_quat_is_the_bvh_matrix_product(e):
    for order in ORDERS:
        q = rot.euler_to_quat(e, order)
        assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-14)
        want = np.array([euler_matrix(order, np.degrees(x)) for x in e])
        assert np.abs(_mat(q) - want).max() < 1e-12


@SETTINGS
@given(eulers)
def test_euler_quat_euler_round_trip_all_orders_including_gimbal_lock(e):
    for order in ORDERS:
        q = rot.euler_to_quat(e, order)
        back = rot.quat_to_euler(q, order)
        assert (np.abs(back[:, 1]) <= np.pi / 2 + 1e-15).all()
        assert (np.abs(back) <= np.pi + 1e-12).all()
        # the angles reproduce the rotation to rounding error, even at or next to the lock
        _same_rotation(rot.euler_to_quat(back, order), q, 1e-12)
        m = rot.to_matrix(q)
        _same_rotation(rot.euler_to_quat(rot.matrix_to_euler(m, order), order), q, 1e-12)


@SETTINGS
@given(quat_batches)
def test_quat_euler_quat_round_trip(q):
    for order in ORDERS:
        _same_rotation(rot.euler_to_quat(rot.quat_to_euler(q, order), order), q, 1e-12)
        # unnormalised input: the same rotation (next to the lock the first and last angles are
        # ill-conditioned one by one, so compare rotations, not angles)
        _same_rotation(rot.euler_to_quat(rot.quat_to_euler(3.7 * q, order), order), q, 1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_gimbal_lock_exact_and_one_ten_millionth_away(order):
    rng = np.random.default_rng(0)
    for d in (0.0, 1e-7, np.radians(1e-7), 1e-10):
        for sign in (1.0, -1.0):
            e = np.stack([rng.uniform(-np.pi, np.pi, 500), np.full(500, sign * (np.pi / 2 - d)),
                          rng.uniform(-np.pi, np.pi, 500)], -1)
            q = rot.euler_to_quat(e, order)
            back = rot.quat_to_euler(q, order)
            assert np.abs(rot.to_matrix(rot.euler_to_quat(back, order)) - rot.to_matrix(q)).max() < 1e-9
            if d == 0.0:  # the last angle is 0 and the first carries the coupled turn
                assert np.abs(back[:, 2]).max() < 1e-6
                assert np.allclose(np.abs(back[:, 1]), np.pi / 2)


@SETTINGS
@given(eulers, st.sampled_from(ORDERS))
def test_continuous_euler_same_rotations(e, order):
    x = rot.quat_to_euler(rot.euler_to_quat(e, order), order)
    c = rot.continuous_euler(x)
    _same_rotation(rot.euler_to_quat(c, order), rot.euler_to_quat(x, order), 1e-9)
    assert np.array_equal(c[0], x[0])
    assert (np.abs(np.diff(c, axis=0)) <= np.pi + 1e-9).all()


@pytest.mark.parametrize("order", ORDERS)
def test_continuous_euler_spins_are_ramps(order):
    t = np.radians(np.arange(0.0, 1081.0, 2.0))
    for k, axis in enumerate(np.eye(3)):
        q = rot.from_axis_angle(np.broadcast_to(axis, (len(t), 3)), t)
        c = rot.continuous_euler(rot.quat_to_euler(q, order))
        i = order.index("XYZ"[k])
        assert np.allclose(np.diff(c[:, i]), np.radians(2.0), atol=1e-9)
        others = [m for m in range(3) if m != i]
        assert np.abs(np.diff(c[:, others], axis=0)).max() < 1e-9
    # in pieces, with `previous`, the same as at once
    q = rot.from_axis_angle(np.broadcast_to([0.2, 0.9, 0.3] / np.linalg.norm([0.2, 0.9, 0.3]),
                                            (len(t), 3)), t)
    x = rot.quat_to_euler(q, order)
    whole = rot.continuous_euler(x)
    first = rot.continuous_euler(x[:100])
    rest = rot.continuous_euler(x[100:], previous=first[-1])
    assert np.abs(np.concatenate([first, rest]) - whole).max() < 1e-12


def test_unwrap_euler_removes_whole_turns():
    a = np.array([[3.0, 0, 0], [-3.0, 0, 0], [3.1, 0, 0]])
    u = rot.unwrap_euler(a)
    assert np.allclose(u[:, 0], [3.0, 2 * np.pi - 3.0, 3.1])
    assert rot.unwrap_euler(a[:1]) is a[:1] or np.array_equal(rot.unwrap_euler(a[:1]), a[:1])


# ------------------------------------------------------------------- slerp etc.


def _angle_between(a, b):
    return 2 * np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1))


@SETTINGS
@given(quats, quats)
def test_slerp_endpoints_midpoint_short_way(a, b):
    assert np.allclose(rot.slerp(a, b, 0.0), a, atol=1e-12)
    end = rot.slerp(a, b, 1.0)
    _same_rotation(end[None], b[None], 1e-9)
    mid = rot.slerp(a, b, 0.5)
    assert abs(np.linalg.norm(mid) - 1) < 1e-12
    total = _angle_between(a, b)
    assert abs(_angle_between(a, mid) - total / 2) < 1e-6
    assert abs(_angle_between(mid, b) - total / 2) < 1e-6
    assert total <= np.pi + 1e-12  # the short way: never more than a half turn
    _same_rotation(rot.slerp(a, -b, 0.5)[None], mid[None], 1e-9)  # q ~ -q
    ts = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    path = rot.slerp(np.broadcast_to(a, (5, 4)), np.broadcast_to(b, (5, 4)), ts)
    assert np.allclose([_angle_between(a, p) for p in path], total * ts, atol=1e-6)


@SETTINGS
@given(st.lists(quats, min_size=1, max_size=20).map(np.array), st.lists(st.booleans(), min_size=20))
def test_make_continuous(q, flips):
    signs = np.where(np.array(flips[:len(q)]), -1.0, 1.0)[:, None]
    noisy = q * signs
    c = rot.make_continuous(noisy)
    assert (np.sum(c[1:] * c[:-1], -1) >= 0).all()
    assert np.array_equal(c[0], noisy[0])
    _same_rotation(c, noisy, 0.0 + 1e-15)
    # along another axis
    c2 = rot.make_continuous(noisy[None].repeat(2, 0), axis=1)
    assert np.array_equal(c2[0], c)


# --------------------------------------------------------------------- heading


@SETTINGS
@given(quat_batches)
def test_heading_is_the_twist_about_y(q):
    h = rot.heading(q)
    assert np.allclose(h[:, [1, 3]], 0.0) and (h[:, 0] >= 0).all()
    assert np.allclose(np.linalg.norm(h, axis=-1), 1.0)
    swing = rot.multiply(rot.conjugate(h), q)
    ok = np.hypot(q[:, 0], q[:, 2]) > 1e-6  # degenerate: a half turn about a horizontal axis
    # removing the heading leaves a rotation with zero yaw, whose own heading is the identity
    assert np.abs(rot.yaw_angle(swing[ok])).max(initial=0) < 1e-9
    assert np.allclose(rot.heading(swing[ok]), [1, 0, 0, 0], atol=1e-9)
    # what is left turns +Y within the vertical plane through its axis: no twist about +Y
    assert np.abs(swing[ok][:, 2]).max(initial=0) < 1e-9
    # the same twist whichever side the swing is applied on
    assert np.allclose(rot.heading(rot.multiply(q, rot.conjugate(h))[ok]), [1, 0, 0, 0], atol=1e-9)


@SETTINGS
@given(st.floats(-np.pi + 1e-9, np.pi - 1e-9), st.floats(-1.5, 1.5), st.floats(0, 2 * np.pi))
def test_yaw_angle_of_yaw_then_swing(yaw, tilt, tilt_dir):
    axis = np.array([np.cos(tilt_dir), 0.0, np.sin(tilt_dir)])  # horizontal
    swing = rot.from_axis_angle(axis, tilt)
    q = rot.multiply(rot.yaw_quat(yaw), swing)
    assert abs(rot.yaw_angle(q) - yaw) < 1e-9
    assert np.allclose(rot.heading(q), rot.yaw_quat(yaw) * np.sign(np.cos(yaw / 2)), atol=1e-9)
    assert abs(rot.yaw_angle(rot.yaw_quat(yaw)) - yaw) < 1e-12


def test_norm_and_cross_are_numpys_to_the_bit():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(257, 3)) * 10.0 ** rng.integers(-8, 8, size=(257, 1)), rng.normal(size=(257, 3))
    q = rng.normal(size=(5, 31, 4))
    assert np.array_equal(rot.norm(a), np.linalg.norm(a, axis=-1))
    assert np.array_equal(rot.norm(q, keepdims=True), np.linalg.norm(q, axis=-1, keepdims=True))
    assert np.array_equal(rot.norm(np.arange(6).reshape(2, 3)), np.linalg.norm(np.arange(6).reshape(2, 3), axis=-1))
    assert np.array_equal(rot.cross(a, b), np.cross(a, b))
    assert np.array_equal(rot.cross(a, [0.0, 1.0, 0.0]), np.cross(a, [0.0, 1.0, 0.0]))
    assert np.array_equal(rot.cross(a[:, None], b[None, :4]), np.cross(a[:, None], b[None, :4]))
