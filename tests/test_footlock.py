"""msxfer.footlock: feet pinned during the content's contacts by two-bone IK, on synthetic legs
whose contacts are known, and on a perturbed real walk (skipped without the Xia data)."""
from __future__ import annotations

import numpy as np
import pytest

from msxfer import footlock as FL
from msxfer import rotations as rot
from msxfer.bvh import read_bvh
from msxfer.evaluation import metrics as M
from msxfer.footlock import solve
from msxfer.footlock.contacts import contact_mask, lock_weights, reachable_share
from msxfer.footlock.legs import Leg, find_legs, side_of
from msxfer.judge import skeleton_height
from msxfer.legik import knee_hinge, two_bone_ik
from msxfer.motion import Motion, Skeleton, forward_kinematics, world_positions

FPS = 30.0
T = 90
X, Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
ROOT_CH = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
ROT_CH = ("Zrotation", "Yrotation", "Xrotation")
# name, parent, offset: legs hang along -Y, toes point +Z (forward)
JOINTS = (
    ("Hips", -1, (0.0, 0.0, 0.0)),
    ("Spine", 0, (0.0, 10.0, 0.0)),
    ("Head", 1, (0.0, 30.0, 0.0)),
    ("LeftUpLeg", 0, (9.0, -5.0, 0.0)),
    ("LeftLeg", 3, (0.0, -42.0, 0.0)),
    ("LeftFoot", 4, (0.0, -40.0, 0.0)),
    ("LeftToeBase", 5, (0.0, -4.0, 12.0)),
    ("RightUpLeg", 0, (-9.0, -5.0, 0.0)),
    ("RightLeg", 7, (0.0, -42.0, 0.0)),
    ("RightFoot", 8, (0.0, -40.0, 0.0)),
    ("RightToeBase", 9, (0.0, -4.0, 12.0)),
)
LEGS = {"left": (3, 4, 5), "right": (7, 8, 9)}
PLANTED = {"left": (30, 60), "right": (10, 22)}  # frames where the content's foot does not move


def _skeleton(joints=JOINTS) -> Skeleton:
    return Skeleton(tuple(j[0] for j in joints), np.array([j[1] for j in joints]),
                    np.array([j[2] for j in joints], dtype=float),
                    tuple(ROOT_CH if j[1] < 0 else ROT_CH for j in joints))


def _motion(sk: Skeleton, rotations: np.ndarray) -> Motion:
    trans = np.tile(sk.offsets, (len(rotations), 1, 1))
    trans[:, 0] = (3.0, 88.0, -2.0)
    return Motion(sk, rotations, trans, 1.0 / FPS)


def _lift(start: int, end: int) -> np.ndarray:
    """0 on frames [start, end), easing up to 1 within 8 frames outside."""
    f = np.arange(T)
    x = np.clip(np.maximum(start - f, f - (end - 1)) / 8.0, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _leg_rotations(hip_x, knee_x, hip_z=0.0) -> tuple[np.ndarray, np.ndarray]:
    zeros = np.zeros(T)
    hip = rot.multiply(rot.from_axis_angle(np.tile(X, (T, 1)), hip_x + zeros),
                       rot.from_axis_angle(np.tile(Z, (T, 1)), hip_z + zeros))
    return hip, rot.from_axis_angle(np.tile(X, (T, 1)), knee_x + zeros)


def _content_and_output(sideways: float = 0.15) -> tuple[Motion, Motion]:
    """A content whose feet are planted on ``PLANTED`` (knees bent forward, root still, turned 0.4
    rad), and an output whose leg rotations swing (``sideways``: also out of the leg's plane)."""
    sk = _skeleton()
    q = np.tile([1.0, 0.0, 0.0, 0.0], (T, sk.n_joints, 1))
    q[:, 0] = rot.from_axis_angle(np.tile([0.0, 1.0, 0.0], (T, 1)), np.full(T, 0.4))
    out = q.copy()
    t = np.arange(T) / FPS
    for k, (side, (hip, knee, _)) in enumerate(LEGS.items()):
        lift = _lift(*PLANTED[side])
        q[:, hip], q[:, knee] = _leg_rotations(-(0.3 + 0.5 * lift), 0.6 + 1.0 * lift)
        wobble = np.sin(2 * np.pi * 1.3 * t + k)
        out[:, hip], out[:, knee] = _leg_rotations(-(0.3 + 0.5 * lift) + 0.25 * wobble,
                                                   0.6 + 1.0 * lift + 0.2 * np.cos(2 * np.pi * 1.1 * t),
                                                   sideways * wobble)
    return _motion(sk, q), _motion(sk, out)


def _contacts(content: Motion, side: str) -> np.ndarray:
    """The content's contact frames of one foot: its ankle's or its toe's."""
    ankle = LEGS[side][2]
    pos = world_positions(content)[:, [ankle, ankle + 1]]
    return contact_mask(pos, content.fps, skeleton_height(content.skeleton)).any(axis=1)


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def _same_rotation_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max())


@pytest.fixture(scope="module")
def locked():
    content, output = _content_and_output()
    before = (content.rotations.copy(), output.rotations.copy(), output.translations.copy())
    result, info = FL.lock_feet(output, content, blend=0.1)
    return content, output, result, info, before


# ------------------------------------------------------------------------------------- contacts

def test_contact_mask_is_one_definition_and_finds_the_planted_frames(locked):
    assert M.contact_mask is contact_mask
    content = locked[0]
    for side, (s, e) in PLANTED.items():
        mask = _contacts(content, side)
        assert mask[s:e].all()
        assert not mask[np.abs(np.arange(T) - (s + e) / 2) > (e - s) / 2 + 8].any()  # lifted: no contact
        assert len(_segments(mask)) == 1


def test_lock_weights_ramp_smoothly_and_only_near_segments():
    contact = np.zeros(40, dtype=bool)
    contact[10:20] = True
    contact[23:30] = True  # 3 frames after the first segment: its ramp would reach into this one
    pos = np.arange(40.0)[:, None] * np.array([1.0, 0.0, 2.0])
    w, goal = lock_weights(contact, pos, frame_time=0.01, blend=0.05)
    assert np.all(w[:6] == 0) and np.all(w[34:] == 0)  # 5 frames = 0.05 s: the ramp ends at weight 0
    assert np.all(np.diff(w[5:11]) > 0) and 0 < w[6] < w[9] < 1
    assert np.all(w[contact] == 1)
    first, second = pos[10:20].mean(axis=0), pos[23:30].mean(axis=0)
    assert np.allclose(goal[10:20], first) and np.allclose(goal[23:30], second)
    assert np.allclose(goal[6:10], first) and np.allclose(goal[30:34], second)
    # between two near segments the goal passes from one to the other by weight, without a jump
    between = goal[20:23, 0]
    assert first[0] < between.min() and np.all(np.diff(between) > 0) and between.max() < second[0]
    assert np.all(lock_weights(contact, pos, 0.01, 0.0)[0] == contact)


# ----------------------------------------------------------------------------- synthetic legs

def test_planted_feet_stop_sliding_and_follow_the_contents_feet(locked):
    content, output, result, info, _ = locked
    p_con, p_out, p_res = world_positions(content), world_positions(output), world_positions(result)
    assert set(info["legs"]) == {"left", "right"} and info["skipped"] == {} and "reason" not in info
    for side, (_, _, ankle) in LEGS.items():
        mask = _contacts(content, side)
        assert info["legs"][side]["contact_frames"] == mask.sum() and info["legs"][side]["segments"] == 1
        before = M.horizontal_speed(p_out[:, [ankle]], FPS)[mask, 0].mean()
        after = M.horizontal_speed(p_res[:, [ankle]], FPS)[mask, 0].mean()
        assert before > 20.0  # the output really slides (file units / s)
        assert after < 0.1 * before, (side, before, after)
        for s, e in _segments(mask):  # the content's ankle, shifted by the mean output - content
            goal = p_con[s:e, ankle] + (p_out[s:e, ankle] - p_con[s:e, ankle]).mean(axis=0)
            assert np.abs(p_res[s:e, ankle] - goal).max() < 1e-6


def test_only_the_legs_rotate_and_far_frames_are_bitwise_identical(locked):
    content, output, result, _, (c_rot, o_rot, o_trans) = locked
    assert np.array_equal(content.rotations, c_rot) and np.array_equal(output.rotations, o_rot)
    assert np.array_equal(output.translations, o_trans)  # inputs untouched
    assert np.array_equal(result.translations, output.translations)
    assert result.n_frames == output.n_frames and result.frame_time == output.frame_time
    legs = [j for chain in LEGS.values() for j in chain]
    others = [j for j in range(len(JOINTS)) if j not in legs]
    assert np.array_equal(result.rotations[:, others], output.rotations[:, others])
    assert np.abs(np.linalg.norm(result.rotations, axis=-1) - 1.0).max() < 1e-9
    ramp = 3  # 0.1 s at 30 fps
    near = np.zeros(T, dtype=bool)
    for side in LEGS:
        for s, e in _segments(_contacts(content, side)):
            near[max(0, s - ramp):e + ramp] = True
    assert (~near).sum() >= 10
    assert np.array_equal(result.rotations[~near], output.rotations[~near])
    changed = np.abs(result.rotations - output.rotations).max(axis=(1, 2)) > 1e-6
    assert changed[near].mean() > 0.9
    bones = M.bone_lengths(world_positions(result), result.skeleton.parents)
    assert np.allclose(bones, M.bone_lengths(world_positions(output), output.skeleton.parents), atol=1e-9)


def _without_toes(m: Motion) -> Motion:
    names = tuple(n.replace("ToeBase", "Tip") for n in m.skeleton.names)  # no child named "toe"
    return m.copy(skeleton=Skeleton(names, m.skeleton.parents, m.skeleton.offsets, m.skeleton.channels))


def test_ankles_keep_their_world_orientation_where_no_toe_is_held():
    content, output = map(_without_toes, _content_and_output())
    result, info = FL.lock_feet(output, content)
    assert all(leg["toe"] is None and leg["changed_frames"] > 0 for leg in info["legs"].values())
    r_out, r_res = forward_kinematics(output)[0], forward_kinematics(result)[0]
    for _, _, ankle in LEGS.values():
        assert _same_rotation_error(r_out[:, ankle], r_res[:, ankle]) < 1e-6
        assert not np.allclose(result.rotations[:, ankle], output.rotations[:, ankle])  # its local one changed


def test_planted_toes_follow_the_contents_toes(locked):
    """The model's foot turns while the toe is planted; the lock turns it back so the toe stays."""
    content, output, result, info, _ = locked
    p_con, p_out, p_res = world_positions(content), world_positions(output), world_positions(result)
    for side, (_, _, ankle) in LEGS.items():
        toe = ankle + 1
        assert info["legs"][side]["toe_frames"] > 0
        mask = contact_mask(p_con[:, [toe]], FPS, skeleton_height(content.skeleton))[:, 0]
        before = M.horizontal_speed(p_out[:, [toe]], FPS)[mask, 0].mean()
        after = M.horizontal_speed(p_res[:, [toe]], FPS)[mask, 0].mean()
        assert before > 5.0 and after < 0.1 * before, (side, before, after)
        # the foot keeps its length: only its direction changed
        assert np.allclose(np.linalg.norm(p_res[:, toe] - p_res[:, ankle], axis=-1),
                           np.linalg.norm(JOINTS[toe][2]), atol=1e-9)


def test_the_knee_keeps_bending_in_its_plane():
    content, output = _content_and_output(sideways=0.0)  # the legs swing within their own plane
    result, _ = FL.lock_feet(output, content)
    p_out, p_res = world_positions(output), world_positions(result)
    for hip, knee, ankle in LEGS.values():
        def normal(p):
            n = np.cross(p[:, knee] - p[:, hip], p[:, ankle] - p[:, hip])
            return n / np.linalg.norm(n, axis=-1, keepdims=True)
        assert np.einsum("ti,ti->t", normal(p_out), normal(p_res)).min() > 1 - 1e-9
        # and it still bends forward (+Z of the hips, turned 0.4 rad about +Y): no knee flipped back
        forward = rot.rotate(output.rotations[:, 0], np.tile(Z, (T, 1)))
        mid = 0.5 * (p_res[:, hip] + p_res[:, ankle])
        assert np.einsum("ti,ti->t", p_res[:, knee] - mid, forward).min() > 0


def test_the_knee_stays_a_hinge(locked):
    """Seen from the thigh, the leg plane's normal (the knee's bend axis) does not move."""
    _, output, result, _, _ = locked
    (r_out, p_out), (r_res, p_res) = forward_kinematics(output), forward_kinematics(result)
    for hip, knee, ankle in LEGS.values():
        def axis(r, p):
            n = np.cross(p[:, knee] - p[:, hip], p[:, ankle] - p[:, hip])
            return rot.rotate(rot.conjugate(r[:, hip]), n / np.linalg.norm(n, axis=-1, keepdims=True))
        assert np.abs(axis(r_out, p_out) - axis(r_res, p_res)).max() < 1e-9


def _one_frame(pose_knee: float) -> Motion:
    sk = _skeleton()
    q = np.tile([1.0, 0.0, 0.0, 0.0], (1, sk.n_joints, 1))
    q[0, 3] = rot.from_axis_angle(X, -0.5 * pose_knee)
    q[0, 4] = rot.from_axis_angle(X, pose_knee)
    trans = sk.offsets[None].copy()
    trans[0, 0] = (0.0, 88.0, 0.0)
    return Motion(sk, q, trans, 1.0 / FPS)


def _solve(m: Motion, target) -> tuple[Motion, np.ndarray]:
    legs, _ = find_legs(m)
    leg = next(leg for leg in legs if leg.label == "left")
    wr, wp = forward_kinematics(m)
    new, unreachable = two_bone_ik(wr, wp, m.skeleton.parents, leg, np.asarray(target, float)[None], X)
    q = m.rotations.copy()
    for j, r in zip((leg.hip, leg.knee, leg.ankle), new):
        q[:, j] = r
    return m.copy(rotations=q), unreachable


def test_the_knee_bends_the_way_it_bent_for_a_target_off_the_leg_line():
    m = _one_frame(0.1)  # nearly straight, knee slightly forward (+Z)
    p0 = world_positions(m)[0]
    target = p0[5] + np.array([0.0, 6.0, 20.0])  # well forward: the old knee is behind the new hip-target line
    out, unreachable = _solve(m, target)
    p1 = world_positions(out)[0]
    assert not unreachable.any() and np.linalg.norm(p1[5] - target) < 1e-6
    line = (target - p1[3]) / np.linalg.norm(target - p1[3])
    bend = (p1[4] - p1[3]) - np.dot(p1[4] - p1[3], line) * line
    assert bend[2] > 1.0 and abs(bend[0]) < 1e-9  # forward, in the leg's own plane (x = const)


@pytest.mark.parametrize("knee", [0.7, 0.0])
def test_an_unreachable_target_stretches_the_leg_toward_it_without_nan(knee):
    m = _one_frame(knee)
    p0 = world_positions(m)[0]
    hip, ankle = p0[3], p0[5]
    target = hip + np.array([60.0, -150.0, 80.0])  # far beyond the 82 units of the leg
    out, unreachable = _solve(m, target)
    p1 = world_positions(out)[0]
    assert unreachable.all() and np.isfinite(out.rotations).all()
    assert np.linalg.norm(p1[5] - target) < np.linalg.norm(ankle - target) - 1.0
    direction = (target - hip) / np.linalg.norm(target - hip)
    assert np.allclose(p1[5], hip + 82.0 * direction, atol=1e-6)  # straight, pointing at the target
    assert np.allclose(np.linalg.norm(p1[[4, 5]] - p1[[3, 4]], axis=-1), [42.0, 40.0])


@pytest.mark.parametrize("knee, offset", [(0.0, (0.0, 20.0, 0.0)),  # straight leg, target on its line
                                          (0.7, None),                # target at the hip itself
                                          (0.7, (0.0, 10.0, -30.0))])  # reachable, behind
def test_degenerate_targets_give_finite_unit_rotations(knee, offset):
    m = _one_frame(knee)
    p0 = world_positions(m)[0]
    target = p0[3] if offset is None else p0[5] + np.array(offset)
    out, _ = _solve(m, target)
    assert np.isfinite(out.rotations).all()
    assert np.abs(np.linalg.norm(out.rotations, axis=-1) - 1.0).max() < 1e-9
    p1 = world_positions(out)[0]
    assert np.allclose(np.linalg.norm(p1[[4, 5]] - p1[[3, 4]], axis=-1), [42.0, 40.0])
    if offset is not None:  # reachable: reached
        assert np.linalg.norm(p1[5] - target) < 1e-6
    else:  # as close as the leg folds (|42 - 40| = 2)
        assert np.linalg.norm(p1[5] - target) == pytest.approx(2.0, abs=1e-6)


def test_an_output_equal_to_its_content_is_left_bit_for_bit(xia_dir):
    content = read_bvh(xia_dir / "angry_01_000.bvh")
    result, info = FL.lock_feet(content.copy(), content)
    assert sum(leg["contact_frames"] for leg in info["legs"].values()) > 0
    assert np.array_equal(result.rotations, content.rotations)
    assert all(leg["changed_frames"] == 0 for leg in info["legs"].values())


def test_the_feet_move_during_a_contact_as_the_contents_do():
    """A content foot that creeps while planted: the locked output creeps the same way, shifted."""
    content, output = _content_and_output()
    creep = content.copy()
    creep.translations[:, 0, 0] += np.linspace(0.0, 3.0, T)  # the whole body drifts 3 units in x
    shifted = output.copy()
    shifted.translations[:, 0, 0] += np.linspace(0.0, 3.0, T)
    result, _ = FL.lock_feet(shifted, creep)
    p_c, p_o, p_r = world_positions(creep), world_positions(shifted), world_positions(result)
    for side, (_, _, ankle) in LEGS.items():
        for s, e in _segments(_contacts(creep, side)):
            goal = p_c[s:e, ankle] + (p_o[s:e, ankle] - p_c[s:e, ankle]).mean(axis=0)
            assert np.abs(p_r[s:e, ankle] - goal).max() < 1e-6


def test_knee_hinge_is_the_axis_the_knee_turns_about():
    h = np.array([0.96, 0.1, -0.26])
    h /= np.linalg.norm(h)
    rng = np.random.default_rng(1)
    angles = rng.uniform(0.05, 1.5, 200)
    q = rot.from_axis_angle(np.tile(h, (200, 1)), angles)
    q[::3] *= -1  # the same rotations written the other way round
    assert np.allclose(knee_hinge(q), h)
    assert knee_hinge(np.tile([1.0, 0.0, 0.0, 0.0], (50, 1))) is None  # a knee that never bends
    # a knee that stays nearly straight (5 degrees at most) tells nothing: its axes are noise
    wobble = rot.from_axis_angle(rot.normalize(rng.normal(size=(200, 3))), rng.uniform(0, np.radians(5), 200))
    assert knee_hinge(wobble) is None


def test_a_typical_pose_gives_the_hinge_of_knees_that_hardly_bend():
    content, output = _content_and_output()
    straight = content.rotations.copy()
    for _, knee, _ in LEGS.values():
        straight[:, knee] = rot.from_axis_angle(np.tile(X, (T, 1)), np.full(T, 0.05))
    content = content.copy(rotations=straight)
    _, info = FL.lock_feet(content.copy(rotations=straight.copy()), content)
    assert info["legs"] == {} and "hardly bends" in info["skipped"]["left"]
    typical = np.tile([1.0, 0.0, 0.0, 0.0], (len(JOINTS), 1))
    typical[[4, 8]] = rot.from_axis_angle(X, 0.4)
    out = content.copy(rotations=straight.copy())
    out.rotations[:, 4] = output.rotations[:, 4]  # the left knee bends in the output
    result, info = FL.lock_feet(out, content, typical=typical)
    assert set(info["legs"]) == {"left", "right"} and info["legs"]["left"]["changed_frames"] > 0


def test_a_knee_whose_hinge_is_not_the_leg_planes_normal_stays_on_its_hinge():
    """The shin hangs a little forward of the thigh's line and the knee turns about a tilted axis, so
    the hip-knee-ankle plane's normal is not the hinge: only the hinge angle may change."""
    joints = list(JOINTS)
    joints[5] = ("LeftFoot", 4, (0.0, -40.0, 6.0))
    joints[9] = ("RightFoot", 8, (0.0, -40.0, 6.0))
    sk = _skeleton(tuple(joints))
    content, output = _content_and_output()
    h = np.array([np.cos(0.3), np.sin(0.3) * 0.2, np.sin(0.3)])
    h /= np.linalg.norm(h)
    q_c, q_o = content.rotations.copy(), output.rotations.copy()
    for _, knee, _ in LEGS.values():
        for q in (q_c, q_o):
            angle = 2 * np.arctan2(np.linalg.norm(q[:, knee, 1:], axis=-1), q[:, knee, 0]) * np.sign(q[:, knee, 1])
            q[:, knee] = rot.from_axis_angle(np.tile(h, (T, 1)), angle)
    content, output = _motion(sk, q_c), _motion(sk, q_o)
    result, info = FL.lock_feet(output, content)
    assert all(leg["changed_frames"] > 0 for leg in info["legs"].values())
    for _, knee, _ in LEGS.values():
        v = result.rotations[:, knee, 1:]
        off_axis = v - np.outer(v @ h, h)
        assert np.abs(off_axis).max() < 1e-9
        assert not np.allclose(result.rotations[:, knee], output.rotations[:, knee])


def test_locked_real_legs_stay_within_the_training_data(xia_dir):
    """The knees of locked transfers turn as captured knees do (a twist would show as rotations many
    standard deviations away from the training data's)."""
    import msxfer
    from msxfer import features as feat
    from msxfer.pipeline import style_from_motions, transfer

    ck = msxfer.load_checkpoint()
    content = read_bvh(xia_dir / "neutral_01_000.bvh")
    style = style_from_motions([(read_bvh(xia_dir / "childlike_13_000.bvh"), "style")], ck)
    legs = [content.skeleton.index(n) for n in ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg")]

    def farthest(m):
        x, _, _ = feat.motion_to_features(feat.resample(m, ck.fps), ck.tj)
        return np.abs(ck.x_norm.transform(x)).max(axis=1).reshape(-1, 4)[legs].max()

    free = transfer(content, style, ck, 1.0, "c", foot_lock=False)
    locked, info = FL.lock_feet(free, content)
    assert sum(leg["changed_frames"] for leg in info["legs"].values()) > 50
    assert farthest(locked) < max(8.0, 2.0 * farthest(free)), (farthest(free), farthest(locked))


# ------------------------------------------------------------------------------ which legs

def test_a_skeleton_without_legs_comes_back_unchanged_with_a_reason():
    joints = (("Root", -1, (0.0, 0.0, 0.0)), ("Spine", 0, (0.0, 10.0, 0.0)), ("Head", 1, (0.0, 30.0, 0.0)),
              ("LeftArm", 1, (15.0, 25.0, 0.0)), ("LeftHand", 3, (20.0, 0.0, 0.0)))
    sk = _skeleton(joints)
    rng = np.random.default_rng(0)
    q = rot.normalize(rng.normal(size=(T, sk.n_joints, 4)))
    content, output = _motion(sk, q), _motion(sk, rot.normalize(q + 0.1))
    result, info = FL.lock_feet(output, content)
    assert result is not output
    assert np.array_equal(result.rotations, output.rotations)
    assert np.array_equal(result.translations, output.translations)
    assert info["legs"] == {} and "no leg" in info["reason"]
    assert set(info["skipped"]) == {"left", "right"}
    cut = output.copy(rotations=output.rotations[:10], translations=output.translations[:10])
    short, reason = FL.lock_feet(cut, content)
    assert np.array_equal(short.rotations, output.rotations[:10]) and "frame count" in reason["reason"]


def test_a_side_that_cannot_be_used_is_skipped_and_said():
    joints = list(JOINTS)
    joints[9] = ("RightFoot", 0, (-9.0, -87.0, 0.0))  # hangs from the root: no knee, no hip
    joints[4] = ("LeftLeg", 3, (0.0, 0.0, 0.0))  # a thigh of zero length
    rest = np.tile([1.0, 0, 0, 0], (T, len(joints), 1))
    legs, skipped = find_legs(_motion(_skeleton(tuple(joints)), rest))
    assert legs == []
    assert "too short" in skipped["right"] and "zero length" in skipped["left"]
    content, output = _content_and_output()
    joints = list(JOINTS)
    joints[9] = ("RightFoot", 0, (-9.0, -87.0, 0.0))
    sk = _skeleton(tuple(joints))
    result, info = FL.lock_feet(_motion(sk, output.rotations), _motion(sk, content.rotations))
    assert set(info["legs"]) == {"left"} and "too short" in info["skipped"]["right"]
    assert np.array_equal(result.rotations[:, 9], output.rotations[:, 9])
    assert not np.array_equal(result.rotations[:, 4], output.rotations[:, 4])


@pytest.mark.parametrize("name, side", [("LeftFoot", "left"), ("RightAnkle", "right"), ("l_ankle", "left"),
                                        ("LFoot", "left"), ("foot.R", "right"), ("Foot", "Foot"),
                                        ("lFoot", "left"), ("rfoot", "right"), ("Bip01_R_Foot", "right"),
                                        ("mixamorig:LeftFoot", "left"), ("rotation", "rotation")])
def test_sides_are_read_from_joint_names(name, side):
    assert side_of(name) == side


# ------------------------------------------------------------------------------- real data

def test_a_perturbed_real_walk_stops_sliding(xia_dir):
    content = read_bvh(xia_dir / "angry_01_000.bvh")
    sk = content.skeleton
    output = content.copy()
    t = np.arange(content.n_frames) * content.frame_time
    n = content.n_frames
    for j in ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"):
        k = sk.index(j)
        wobble = rot.from_axis_angle(np.tile(X, (n, 1)), 0.15 * np.sin(2 * np.pi * 1.7 * t + k))
        output.rotations[:, k] = rot.multiply(output.rotations[:, k], wobble)
    result, info = FL.lock_feet(output, content)
    assert {leg["ankle"] for leg in info["legs"].values()} == {"LeftFoot", "RightFoot"}
    scale, feet = skeleton_height(sk), M.foot_joints(sk.names)
    pc, po, pr = world_positions(content), world_positions(output), world_positions(result)
    _, slide_out, _ = M.foot_sliding(pc, po, feet, content.fps, scale)
    _, slide_res, _ = M.foot_sliding(pc, pr, feet, content.fps, scale)
    assert slide_out > 10.0 and slide_res < 0.15 * slide_out, (slide_out, slide_res)
    # the ankles move during contacts as the content's do, no more
    ankles = [sk.index("LeftFoot"), sk.index("RightFoot")]
    ankle_content, ankle_out, _ = M.foot_sliding(pc, po, ankles, content.fps, scale)
    assert M.foot_sliding(pc, pr, ankles, content.fps, scale)[1] < min(1.2 * ankle_content, 0.2 * ankle_out)
    assert np.isfinite(result.rotations).all() and M.quat_norm_error(result) < 1e-9
    assert np.array_equal(result.translations, output.translations)
    assert M.bone_length_error(result, content, pr, pc) < 1e-9


def test_a_leg_carried_by_an_earlier_legs_joints_is_seen():
    parents = np.array([-1, 0, 1, 2, 3, 2, 5, 6])  # root, hip 1, knee 1, ankle 1, toe; hip 2 under knee 1
    first = Leg("a", 1, 2, 3, 4)
    assert solve._moved_by([first], Leg("b", 5, 6, 7, None), parents)
    assert not solve._moved_by([Leg("b", 5, 6, 7, None)], first, parents)


def test_forward_kinematics_of_some_joints_is_that_of_all_there():
    content, _ = _content_and_output()
    full_rot, full_pos = forward_kinematics(content)
    some_rot, some_pos = forward_kinematics(content, [5])  # the left ankle: root, hip, knee, ankle
    chain = [0, 3, 4, 5]
    assert np.array_equal(some_rot[:, chain], full_rot[:, chain]) and np.array_equal(some_pos[:, chain], full_pos[:, chain])
    others = [j for j in range(len(JOINTS)) if j not in chain]
    assert np.isnan(some_pos[:, others]).all() and np.isnan(some_rot[:, others]).all()


# ------------------------------------------------------------- blocks, in place, the same bits

def _rehung(parents: dict[int, int]) -> tuple[Motion, Motion]:
    """``_content_and_output`` on the test skeleton with some joints hung elsewhere."""
    joints = tuple((n, parents.get(j, p), off) for j, (n, p, off) in enumerate(JOINTS))
    content, output = _content_and_output()
    sk = _skeleton(joints)
    return _motion(sk, content.rotations), _motion(sk, output.rotations)


SKELETONS = {"two legs": {}, "right leg under the left knee": {7: 4}, "two ankles on one knee": {9: 4}}


@pytest.mark.parametrize("kind", SKELETONS)
def test_the_lock_in_blocks_of_frames_and_in_place_gives_the_bits_of_one_pass(kind, monkeypatch):
    from msxfer import motion as MO

    content, output = _rehung(SKELETONS[kind])
    before = output.rotations.copy()
    whole, info = FL.lock_feet(output, content)
    assert sum(e["changed_frames"] + e.get("toe_frames", 0) for e in info["legs"].values()) > 10, info
    assert np.array_equal(output.rotations, before)  # not in place: the input is left as it is
    monkeypatch.setattr(solve, "IK_BLOCK", 7)
    monkeypatch.setattr(MO, "FK_BLOCK", 5)
    blocks, _ = FL.lock_feet(output, content)
    assert np.array_equal(blocks.rotations, whole.rotations)
    mine = output.copy()
    same, _ = FL.lock_feet(mine, content, in_place=True)
    assert same is mine and np.array_equal(mine.rotations, whole.rotations)
    assert np.array_equal(mine.translations, whole.translations)


@pytest.mark.parametrize("kind", SKELETONS)
def test_the_toe_hold_reads_the_pose_it_would_compute_anew(kind, monkeypatch):
    """The toe hold reuses the forward kinematics of the pose before the IK, updated on the IK's
    frames (``_leg_pose``): the bits of a fresh pass over the posed legs."""
    content, output = _rehung(SKELETONS[kind])
    reused, _ = FL.lock_feet(output, content)
    monkeypatch.setattr(solve, "_leg_pose", lambda *a: None)  # _hold_toes then computes the pose itself
    fresh, _ = FL.lock_feet(output, content)
    assert np.array_equal(reused.rotations, fresh.rotations)


def test_forward_kinematics_in_blocks_of_frames_is_one_pass(monkeypatch):
    from msxfer import motion as MO

    content, _ = _content_and_output()
    rot_1, pos_1 = MO.chain_kinematics(content, [5, 10])
    monkeypatch.setattr(MO, "FK_BLOCK", 4)
    rot_b, pos_b = MO.chain_kinematics(content, [5, 10])
    none, pos_only = MO.chain_kinematics(content, [5, 10], rotations=False)
    assert np.array_equal(rot_b.data, rot_1.data) and np.array_equal(pos_b.data, pos_1.data)
    assert none is None and np.array_equal(pos_only.data, pos_1.data)


@pytest.mark.parametrize("block", [8192, 5])
def test_forward_kinematics_of_two_motions_side_by_side_is_that_of_each(block, monkeypatch):
    from msxfer import motion as MO

    content, output = _content_and_output()
    output.translations[:, 4] *= 1.1  # other bone lengths too
    alone = [MO.chain_kinematics(m, [6, 10]) for m in (content, output)]
    monkeypatch.setattr(MO, "FK_BLOCK", block)
    (none, pos_c), (rot_o, pos_o) = MO.chain_kinematics_many([content, output], [6, 10], [False, True])
    assert none is None and np.array_equal(pos_c.data, alone[0][1].data)
    assert np.array_equal(rot_o.data, alone[1][0].data) and np.array_equal(pos_o.data, alone[1][1].data)


def test_the_reachable_share_of_a_placement_shift():
    r = np.array([1.0, 1.0])
    d = np.array([[0.0, -0.6, 0.0], [0.0, -0.8, 0.0]])
    assert reachable_share(d, np.array([0.0, 0.0, 0.1]), r) == 1.0  # within reach already
    assert reachable_share(d, np.zeros(3), r) == 1.0  # no shift
    x = reachable_share(d, np.array([0.0, 0.0, 1.0]), r)  # |(0, -0.8, x)| = 1 -> x = 0.6
    assert x == pytest.approx(0.6)
    # a frame out of reach whatever the shift is does not count
    assert reachable_share(np.vstack([d, [[0.0, -1.5, 0.0]]]), np.array([0.0, 0.0, 1.0]),
                              np.ones(3)) == pytest.approx(0.6)


def test_a_placement_the_leg_cannot_reach_moves_toward_the_contents_and_the_foot_stays(xia_dir):
    """An output whose foot lands farther than its leg reaches from the hip (the leg swung forward
    on a real walk, whose planted legs are nearly straight): the lock shortens that contact's shift
    toward the content's own placement, so that the IK reaches every goal and the planted foot
    moves as the content's does, instead of the leg stretching after a goal and the foot sliding."""
    content = read_bvh(xia_dir / "angry_01_000.bvh")
    sk = content.skeleton
    output = content.copy()
    k = sk.index("LeftUpLeg")
    output.rotations[:, k] = rot.multiply(output.rotations[:, k], rot.from_axis_angle(X, 0.35))
    result, info = FL.lock_feet(output, content)
    assert info["legs"]["left"]["unreachable_frames"] == 0 and info["legs"]["left"]["changed_frames"] > 0
    ankle, scale = [sk.index("LeftFoot")], skeleton_height(sk)
    pc, pr = world_positions(content), world_positions(result)
    slide_content, slide_result, _ = M.foot_sliding(pc, pr, ankle, content.fps, scale)
    assert slide_result < 1.05 * slide_content, (slide_content, slide_result)  # was 1.7x


# ------------------------------------------------------------------ a group of clips in one pass

def _cuts() -> list[tuple[Motion, Motion]]:
    """Pieces of the synthetic walk, some starting or ending inside a contact, one on longer legs."""
    content, output = _content_and_output()
    pieces = []
    for k, (a, b) in enumerate([(0, 45), (40, 90), (5, 90), (12, 20), (0, 90), (55, 56)]):
        c = content.copy(rotations=content.rotations[a:b].copy(), translations=content.translations[a:b].copy())
        o = output.copy(rotations=output.rotations[a:b].copy(), translations=output.translations[a:b].copy())
        if k == 2:  # other bone lengths: another body height
            sk = _skeleton(tuple((n, p, tuple(1.3 * np.array(off))) for n, p, off in JOINTS))
            c, o = (Motion(sk, m.rotations, 1.3 * m.translations, m.frame_time) for m in (c, o))
        pieces.append((c, o))
    return pieces


@pytest.mark.parametrize("typical", ["mean pose", None])
@pytest.mark.parametrize("group_frames", [8192, 100])
def test_clips_locked_in_one_pass_get_the_bits_and_info_of_each_alone(typical, group_frames, monkeypatch):
    pieces = _cuts()
    left = [_contacts(c, "left") for c, _ in pieces]
    assert left[0][-1] and left[1][0], "a clip ending in a contact before one starting in one"
    pose = None if typical is None else np.tile([np.cos(0.3), np.sin(0.3), 0.0, 0.0], (len(JOINTS), 1))
    alone = [FL.lock_feet(o, c, typical=pose) for c, o in pieces]
    assert sum(e["changed_frames"] for _, info in alone for e in info["legs"].values()) > 20
    monkeypatch.setattr(FL, "GROUP_CELLS", group_frames * len(JOINTS))
    calls = []
    real = solve.lock_pass
    monkeypatch.setattr(solve, "lock_pass", lambda *a: calls.append(a[-1]) or real(*a))
    together = FL.lock_feet_many([FL.LockJob(o, c, pose) for c, o in pieces])
    assert any(clips is not None and len(clips.starts) > 1 for clips in calls), "some clips went in one pass"
    for (one, info_one), (many, info_many) in zip(alone, together):
        assert np.array_equal(one.rotations, many.rotations)
        assert info_one == info_many
    # in place: the outputs themselves, with the same bits
    outs = [o.copy() for _, o in pieces]
    done = FL.lock_feet_many([FL.LockJob(o, c, pose) for o, (c, _) in zip(outs, pieces)], in_place=True)
    assert all(m is o and np.array_equal(o.rotations, a.rotations) for (m, _), o, (a, _) in zip(done, outs, alone))


def test_a_clip_whose_lock_fails_fails_alone(monkeypatch):
    pieces = _cuts()
    alone = [FL.lock_feet(o, c) for c, o in pieces]
    bad = pieces[1][1]
    bad.translations[0, 0, 0] = 12345.0  # the mark of the clip whose lock raises
    real = solve.lock_pass

    def failing(output, *a):
        if (output.translations[:, 0, 0] == 12345.0).any():
            raise ValueError("this clip's lock fails")
        return real(output, *a)

    monkeypatch.setattr(solve, "lock_pass", failing)
    done = FL.lock_feet_many([FL.LockJob(o, c) for c, o in pieces], catch=(ValueError,))
    assert isinstance(done[1], ValueError)
    assert all(np.array_equal(d[0].rotations, a[0].rotations) for k, (d, a) in enumerate(zip(done, alone)) if k != 1)
    with pytest.raises(ValueError):
        FL.lock_feet_many([FL.LockJob(o, c) for c, o in pieces])  # without catch the error is the caller's


def test_real_walks_locked_in_one_pass_get_the_bits_of_each_alone(xia_dir):
    files = sorted(xia_dir.glob("*.bvh"))[:6]
    pairs = []
    for k, f in enumerate(files):
        content = read_bvh(f)
        q = content.rotations.copy()
        legs, _ = find_legs(content)
        wobble = rot.from_axis_angle(np.tile(X, (content.n_frames, 1)), 0.2 * np.sin(np.arange(content.n_frames) / 9.0 + k))
        for leg in legs:
            q[:, leg.hip] = rot.multiply(q[:, leg.hip], wobble)
        pairs.append((content, content.copy(rotations=q)))
    alone = [FL.lock_feet(o, c) for c, o in pairs]
    together = FL.lock_feet_many([FL.LockJob(o, c) for c, o in pairs])
    assert sum(e["changed_frames"] for _, info in alone for e in info["legs"].values()) > 100
    for (one, info_one), (many, info_many) in zip(alone, together):
        assert np.array_equal(one.rotations, many.rotations) and info_one == info_many


def test_the_lock_walks_a_leg_through_twist_joints_whatever_their_axes(xia_dir):
    """A twist joint along the thigh whose axes are turned against the thigh's (its local rotation is
    not the identity): the knee's new local rotation is relative to the twist joint, not the hip, so
    the locked ankle lands where the lock put it on the same leg without the twist joint."""
    import msxfer
    from msxfer.bvh import parse_bvh
    from msxfer.bvh.writer import format_bvh
    from msxfer.motion import skeleton_height, world_positions
    from msxfer.rig.random_rig import NATIVE, random_rig

    m = read_bvh(xia_dir / "neutral_01_000.bvh")
    m = m.copy(rotations=m.rotations[:240], translations=m.translations[:240])
    ck = msxfer.load_checkpoint("xia-any-rig")
    style = msxfer.style_from_bank("old", ck)
    outs = []
    for extra in ({}, {"twists": ["thigh"], "rolls": "all"}):
        f, info = random_rig(m, 0, fix=NATIVE | extra)
        f = parse_bvh(format_bvh(f), "rig")
        outs.append(info.read_back(world_positions(msxfer.transfer(f, style, ck, foot_lock=True))))
    assert np.abs(outs[1] - outs[0]).max() / skeleton_height(m.skeleton) < 1e-3
