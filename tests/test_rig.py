"""msxfer.rig: joint roles, axes, retargeting onto the checkpoint's skeleton and back."""
from __future__ import annotations

import json

import numpy as np
import pytest

from msxfer.bvh import read_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.motion import world_positions
from msxfer.rig import RigError, checkpoint_rig, find_roles, load_joint_map
from msxfer.rig.names import parse
from msxfer.footlock import lock_feet
from msxfer.pipeline import (_change, _finish_on_checkpoint, hold_unseen, prepare, style_from_bank, style_from_motions,
                             stylize, transfer)
from msxfer.rig.reexpress import reexpress, to_file

HEIGHT = 23.88  # the Xia skeleton's rest height (checkpoint units)


@pytest.fixture(scope="module")
def ck():
    return load_checkpoint("xia")  # the rest pose's reading, which these tests are of


@pytest.fixture(scope="module")
def ck_mapping(ck):
    """The shipped checkpoint without its fill of the roleless joints (``rig.fill``): what the mapping
    alone does, so that a mapped file and its original read the same finger values."""
    import copy

    c = copy.copy(ck)
    c.fill = None
    return c


@pytest.fixture(scope="module")
def walk(xia_dir):
    return read_bvh(xia_dir / "neutral_01_000.bvh")


@pytest.mark.parametrize("name,kind,side", [
    ("mixamorig:LeftUpLeg", "upper_leg", "left"), ("Bip01_R_Calf", "lower_leg", "right"), ("lThigh", "upper_leg", "left"),
    ("UpperArm_L", "upper_arm", "left"), ("foot.R", "foot", "right"), ("LHipJoint", None, "left"),
    ("rcollar", "shoulder", "right"), ("lShldr", "upper_arm", "left"), ("CC_Base_L_Thigh", "upper_leg", "left"),
    ("LeftHip", "upper_leg", "left"), ("Hips", "hips", None), ("pelvis.L", None, "left"), ("Spine1", "spine", None),
    ("LeftWrist", "hand", "left"), ("LeftForeArmRoll", None, "left"), ("RightToe_End", None, "right")])
def test_names(name, kind, side):
    assert parse(name) == (kind, side)


@pytest.mark.parametrize("file,roles", [
    ("mixamo_freebvh.bvh", {"hips": "mixamorig:Hips", "chest": "mixamorig:Spine2", "left_upper_arm": "mixamorig:LeftArm",
                            "left_shoulder": "mixamorig:LeftShoulder", "right_lower_leg": "mixamorig:RightLeg"}),
    ("bandai1_bow_active_001.bvh", {"hips": "Hips", "chest": "Chest", "left_upper_arm": "UpperArm_L",
                                    "right_foot": "Foot_R", "left_toe": "Toes_L"}),
    ("daz_cmu_02_03.bvh", {"hips": "hip", "chest": "chest", "left_upper_arm": "lshoulder", "left_shoulder": "lcollar",
                           "left_upper_leg": "lhip", "right_lower_leg": "rknee"}),
    ("boxing_toes_assimp.bvh", {"chest": "Chest", "left_shoulder": "LeftCollar", "left_upper_arm": "LeftShoulder",
                                "left_forearm": "LeftElbow", "left_hand": "LeftWrist", "left_upper_leg": "LeftHip"}),
    ("makehuman_163j_6ch.bvh", {"hips": "root", "left_upper_arm": "upperarm01.L", "left_forearm": "lowerarm01.L",
                                "left_upper_leg": "upperleg01.L", "left_hand": "wrist.L"}),
])
def test_roles_of_real_files(wild_dir, file, roles):
    found = find_roles(read_bvh(wild_dir / file).skeleton, name=file).named()
    assert {r: found.get(r) for r in roles} == roles


@pytest.mark.parametrize("file,says", [("ganimator_crab_dance.bvh", "no joint found for the head"),
                                       ("ganimator_elephant_idle1.bvh", "degrees from up")])
def test_non_humanoids_get_one_clear_error(wild_dir, ck, file, says):
    m = read_bvh(wild_dir / file)
    with pytest.raises(RigError) as e:
        checkpoint_rig(m, ck, None, file)
    msg = str(e.value)
    assert msg.startswith(file) and says in msg and "--joint-map" in msg and "\n" not in msg


def test_joint_map_overrides_and_checks(tmp_path, wild_dir):
    sk = read_bvh(wild_dir / "mixamo_freebvh.bvh").skeleton
    path = tmp_path / "map.json"
    path.write_text(json.dumps({"chest": "mixamorig:Spine1"}))
    assert find_roles(sk, load_joint_map(path)).named()["chest"] == "mixamorig:Spine1"
    path.write_text(json.dumps({"chest": "NoSuchJoint"}))
    with pytest.raises(RigError, match="no such joint"):
        find_roles(sk, load_joint_map(path), "f.bvh")
    path.write_text(json.dumps({"tail": "x"}))
    with pytest.raises(RigError, match="unknown roles tail"):
        load_joint_map(path)


FIXTURES = {  # name: (reexpress options, transfer tolerance in body heights: max, median)
    "mixamo names, Z up (root turned), cm": (dict(names="mixamo", up="Z", scale=7.0), 5e-4, 1e-6),
    "Biped names, A-pose rest, inches": (dict(names="biped", axes="apose", scale=2.54), 5e-4, 1e-6),
    "extra spine joint, root above the hips, XYZ": (dict(insert_spine=True, root_above=True, order="XYZ"), 0.08, 0.01),
    "every joint's axes turned (rest pose lies)": (dict(axes="random"), 0.5, 0.08),
}


def _fingers_filled(m, ck):
    """``m`` with the checkpoint joints no role holds (fingers) at the values the rig fills them
    with: the difference that leaves between a mapped file and its original is the mapping's own."""
    rig = checkpoint_rig(reexpress(m, names="mixamo"), ck)
    out = m.copy()
    for j in set(range(m.skeleton.n_joints)) - rig.ck_roles.mapped():
        out.rotations[:, j] = rig.fill[j]
    return out


@pytest.mark.parametrize("case", list(FIXTURES))
def test_transfer_on_a_reexpressed_clip_matches_the_original(walk, ck_mapping, case):
    """Tolerances: the first two re-express the clip exactly (same bone frames, fingers filled the
    same way), so the joints with roles agree to float error (asserted below 1e-6); the finger
    joints, which the file keeps as they are, differ by the model's small change the checkpoint
    path gives them (measured 1.1e-4 body heights). An extra spine joint changes what the
    three checkpoint spine joints read (the chain is interpolated: measured 0.055 max, 0.007 median
    with the shipped checkpoint, whose style is stronger than its predecessor's, which gave 0.02).
    A rest pose with every bone turned gives no twist reference: the first frame stands in for it,
    and twist about the bones is guessed (measured 0.33 max, 0.05 median). Measured without the fill
    of the fingers (``ck_mapping``), so that both sides read the same finger values and what is left
    is the mapping's own (with the fill, which every file now gets, see
    ``test_a_reexpressed_clip_is_styled_as_the_clip_itself``)."""
    ck = ck_mapping
    opts, tol_max, tol_median = FIXTURES[case]
    m = _fingers_filled(walk, ck)
    style = style_from_bank("old", ck)
    f = reexpress(m, **opts)
    assert checkpoint_rig(f, ck) is not None
    out = world_positions(transfer(f, style, ck, foot_lock=False))
    ref = to_file(world_positions(transfer(m, style, ck, foot_lock=False)), opts.get("up", "Y"), opts.get("scale", 1.0))
    keep = [j for j, n in enumerate(f.skeleton.names) if n not in ("SpineMid", "Root")]
    d = np.linalg.norm(out[:, keep] - ref, axis=-1) / (HEIGHT * opts.get("scale", 1.0))
    assert d.max() < tol_max and np.median(d) < tol_median
    if tol_median < 1e-5:
        roles = sorted(checkpoint_rig(f, ck).roles.mapped())
        assert d[:, [keep.index(j) for j in roles if j in keep]].max() < 1e-6


@pytest.mark.parametrize("opts", [dict(names="mixamo", up="Z", scale=7.0), dict(axes="random"),
                                  dict(insert_spine=True, root_above=True)])
def test_round_trip_is_the_identity(walk, ck, opts):
    f = reexpress(walk, **opts)
    rig = checkpoint_rig(f, ck)
    on_ck = rig.onto(f)
    back = rig.back(f, on_ck, on_ck)
    err = np.abs(world_positions(back) - world_positions(f)).max() / rig.axes.height
    assert err < 1e-6 and np.array_equal(back.translations, f.translations)


def test_onto_keeps_world_bone_directions(walk, ck):
    f = reexpress(walk, names="biped", axes="apose", scale=2.54)
    rig = checkpoint_rig(f, ck)
    p_ck, p_ref = world_positions(rig.onto(f)), world_positions(walk)
    mapped = sorted(rig.ck_roles.mapped())
    assert np.abs(p_ck[:, mapped] - p_ref[:, mapped]).max() < 1e-9 * HEIGHT


def test_file_on_the_checkpoint_skeleton_goes_through_as_before(xia_dir, ck):
    """Bit for bit: no mapping, nothing held, the same numbers as the checkpoint-skeleton path
    (``_finish_on_checkpoint``, the code as it was before the rig; checked against main's own
    output when the rig came in)."""
    from synthetic import manifest_files

    style = style_from_bank("old", ck)
    test_files = manifest_files(xia_dir, "aberman_split", "test")
    for path in test_files[::8]:
        m = read_bvh(path)
        assert checkpoint_rig(m, ck) is None
        item = prepare(m, ck, path.name)
        assert item.rig is None and item.held.size == 0
    m = read_bvh(test_files[0])
    item = prepare(m, ck, "m")
    direct = _finish_on_checkpoint(item, _change(item, stylize([item], style, ck)[0], ck), ck)
    direct, _ = lock_feet(direct, item.content, typical=ck.x_norm.mean.reshape(-1, 4), in_place=True)
    assert np.array_equal(transfer(m, style, ck).rotations, direct.rotations)


def test_unseen_channels_are_held(ck):
    xn = np.zeros((ck.x_norm.mean.size, 10))
    head = ck.skeleton.names.index("Head")
    xn[4 * head + 1] = 0.3  # a head turning where the training data's never does
    xn[4 * 20 + 2] = 40.0  # a hand far outside the training data
    held_x, held = hold_unseen(xn, ck)
    assert set(held) == {head, 20} and not np.any(held_x[4 * head:4 * head + 4]) and not np.any(held_x[80:84])
    assert hold_unseen(np.zeros_like(xn), ck)[1].size == 0


def test_stand_up_for_the_preview(walk):
    """A metre-unit Z-up take beside a Xia clip: stood up (+Y) and as tall as the Xia figure."""
    from msxfer.rig import stand_up

    f = reexpress(walk, names="mixamo", up="Z", scale=0.0564)
    same, up = stand_up([walk, f])
    assert same is walk
    p, q = world_positions(walk), world_positions(up)
    assert np.allclose(q[..., 1], p[..., 1], atol=1e-9 * HEIGHT)  # heights as the Xia clip's
    assert np.ptp(q[..., 1]) > 0.5 * HEIGHT and np.ptp(world_positions(f)[..., 1]) < 0.1 * HEIGHT


def test_elbow_hinge_is_aligned_on_a_cmu_conversion(wild_dir, ck):
    """Aberman et al.'s own example file bends its elbows about an axis 32 degrees from the training
    data's: turned into place, the forearms are styled instead of held (20 sd before, 2 after)."""
    m = read_bvh(wild_dir / "dme_example_mixed_eol.bvh")
    held = {ck.skeleton.names[j] for j in prepare(m, ck, "dme").held}
    assert not held & {"LeftForeArm", "RightForeArm"}, held
    rig = checkpoint_rig(m, ck)
    p = world_positions(rig.onto(m))
    rig_plain = checkpoint_rig(m, ck)
    rig_plain.frames_c = dict(rig_plain.frames_c)
    # the turn is about the bone: the mapped arm points where it did without it
    from msxfer.rig.fit import _checkpoint_side

    sk = ck.skeleton
    base = _checkpoint_side(sk.names, np.asarray(sk.parents, np.int64).tobytes(), np.asarray(sk.offsets).tobytes())[2]
    rig_plain.frames_c.update({j: base[j] for j in base})
    assert any(not np.allclose(base[j], rig.frames_c[j]) for j in base)
    assert np.abs(world_positions(rig_plain.onto(m)) - p).max() < 1e-9 * HEIGHT


def test_forearm_twist_unlike_the_training_data_is_given_its_twist(bandai_dir, ck):
    """Bandai-Namco's forearms twist unlike the training data's (32 sd when read as they are): the
    model reads them with the training twist, so they are styled, not held; the file keeps its own."""
    m = read_bvh(bandai_dir / "dataset-1_bow_active_001.bvh")
    item = prepare(m, ck, "bow")
    names = {ck.skeleton.names[j] for j in item.rig.untwist}
    assert names == {"LeftForeArm", "RightForeArm"}
    assert not names & {ck.skeleton.names[j] for j in item.held}
    back = item.rig.back(m, item.content, item.content)
    assert np.abs(world_positions(back) - world_positions(m)).max() < 1e-6 * item.rig.axes.height


def test_native_check_reads_each_clips_own_up_axis_with_the_skeletons_roles_cached(walk, ck):
    """The checkpoint's own skeleton is native; the same skeleton turned Z-up by its root's rotation
    is not, even right after the skeleton's roles were cached, and a clip of another rig never is."""
    from msxfer import rotations as rot
    from msxfer.rig import is_native
    from msxfer.rig.fit import _rest_roles

    _rest_roles.cache_clear()
    assert is_native(walk, ck.skeleton) and is_native(walk, ck.skeleton)
    assert _rest_roles.cache_info().hits >= 1  # the second file of the rig reuses its roles
    turn = rot.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2)  # Y up -> Z up
    q = walk.rotations.copy()
    q[:, 0] = rot.multiply(np.broadcast_to(turn, q[:, 0].shape), q[:, 0])
    assert not is_native(walk.copy(rotations=q), ck.skeleton)
    assert not is_native(reexpress(walk, names="mixamo"), ck.skeleton)


def test_fit_reuses_a_standing_rest_pose_and_keeps_the_files_own_skeleton(walk, ck):
    """A second take of a rig reuses its skeleton's side of the fit (roles, axes, bone frames); the
    rig still holds the file's own skeleton, and maps both takes as a fit from scratch does."""
    from msxfer.rig.fit import _standing_rest

    m = reexpress(walk, names="mixamo", axes="apose", scale=7.0)
    _standing_rest.cache_clear()
    first, second = checkpoint_rig(m, ck), checkpoint_rig(m, ck)
    assert _standing_rest.cache_info().hits >= 1
    assert second.skeleton is m.skeleton and second.reference == "rest pose"
    assert np.array_equal(first.onto(m).rotations, second.onto(m).rotations)
    assert all(np.array_equal(first.frames_c[j], second.frames_c[j]) for j in first.frames_c)


def test_a_take_that_starts_mid_stride_is_read_in_its_first_frame_that_stands(bandai_dir, ck):
    """Bandai-Namco's rest pose does not stand, so its bone frames are read in a frame of the take:
    the first that stands. A take (or a styled output read back as a style clip) whose first frame
    has a leg swung far out is read in its second frame, with the same bone frames as the take that
    starts there; a take in which no frame stands gets the rest pose's error."""
    from msxfer import rotations as rot

    m = read_bvh(bandai_dir / "dataset-1_walk_normal_001.bvh")
    leg = find_roles(m.skeleton).joints["right_upper_leg"]
    splayed = m.rotations.copy()
    # Bandai-Namco's bones lie along their joint's X axis: a turn about Y swings the leg out
    splayed[0, leg] = rot.multiply(splayed[0, leg], rot.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(80)))
    rig = checkpoint_rig(m.copy(rotations=splayed), ck)
    assert checkpoint_rig(m, ck).reference == "first frame" and rig.reference == "frame 1"
    later = checkpoint_rig(m.copy(rotations=m.rotations[1:], translations=m.translations[1:]), ck)
    assert later.reference == "first frame"
    assert rig.frames_f.keys() == later.frames_f.keys()
    assert all(np.array_equal(rig.frames_f[j], later.frames_f[j]) for j in rig.frames_f)
    never = np.broadcast_to(splayed[:1], m.rotations.shape).copy()
    with pytest.raises(RigError, match="legs do not point the same way"):
        checkpoint_rig(m.copy(rotations=never), ck)


def test_joints_without_a_role_are_held_when_the_checkpoint_was_trained_so(walk, ck):
    """``train --hold-roleless``: the fingers (no role, so no file on another skeleton can give them)
    are read at their training mean in training and in every transfer; the file keeps its own."""
    import copy
    from types import SimpleNamespace

    from msxfer.rig import roleless_joints
    from msxfer.training import hold_roleless

    fingers = roleless_joints(ck.skeleton)
    assert {ck.skeleton.names[j] for j in fingers} == {"LeftFingerBase", "LeftHandIndex1", "LThumb",
                                                       "RightFingerBase", "RightHandIndex1", "RThumb"}
    ch = (4 * fingers[:, None] + np.arange(4)).ravel()
    ds = SimpleNamespace(skeleton=ck.skeleton, x_norm=ck.x_norm, x=np.random.default_rng(0).normal(size=(3, 124, 8)))
    before = ds.x.copy()
    hold_roleless(ds)
    assert np.allclose(ck.x_norm.transform(ds.x)[:, ch], 0.0)
    others = np.setdiff1d(np.arange(124), ch)
    assert np.array_equal(ds.x[:, others], before[:, others])
    assert prepare(walk, ck, "walk").held.size == 0  # a checkpoint trained without it: as before
    held_ck = copy.copy(ck)
    held_ck.extra = dict(ck.extra, hold_roleless=True)
    native = prepare(walk, held_ck, "walk")
    assert set(native.held.tolist()) == set(fingers.tolist())
    assert not native.x[ch].any()
    mapped = prepare(reexpress(walk, names="biped", up="Z", scale=2.54), held_ck, "biped")
    assert np.array_equal(mapped.x[ch].numpy(), native.x[ch].numpy())  # what the model reads there no longer differs
    out = transfer(walk, style_from_bank("old", held_ck), held_ck)
    assert np.abs(np.abs(np.sum(out.rotations[:, fingers] * walk.rotations[:, fingers], -1)) - 1).max() < 1e-9


def test_planar_quaternions_give_the_bits_of_msxfer_rotations():
    """``msxfer.planar`` repeats ``msxfer.rotations``' arithmetic term for term on (4, ...)
    arrays: products (whole, per joint constant, one quaternion), inverses, normalising (zeros
    too) and slerp give the same bits."""
    from msxfer import rotations as rot
    from msxfer import planar as pq

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(5, 70, 4)), rng.normal(size=(5, 70, 4))
    a[0, :4] = 0.0
    c, u = rng.normal(size=(5, 1, 4)), rng.normal(size=4)
    p = pq.planar
    assert np.array_equal(pq.interleaved(pq.multiply(p(a), p(b))), rot.multiply(a, b))
    assert np.array_equal(pq.interleaved(pq.multiply(p(a), p(c))), rot.multiply(a, c))
    assert np.array_equal(pq.interleaved(pq.multiply(u[:, None, None], p(b))), rot.multiply(u, b))
    assert np.array_equal(pq.interleaved(pq.conjugate(p(a))), rot.conjugate(a))
    assert np.array_equal(pq.interleaved(pq.normalize(p(a))), rot.normalize(a))
    q0, q1 = rot.normalize(a[1]), rot.normalize(b[1])
    assert np.array_equal(pq.interleaved(pq.slerp(p(q0), p(q1), 0.3)), rot.slerp(q0, q1, np.full(70, 0.3)))
    assert np.array_equal(pq.interleaved(pq.pick(p(a), [3, 1])), a[[3, 1]])


def test_constant_products_as_matrices_are_the_quaternion_products():
    """``planar.left_matrices``, ``right_matrices`` and ``transform``: ``a p b`` per joint and frame as
    one matrix product, to rounding (a sum of four products, not the products in turn)."""
    from msxfer import planar as pq
    from msxfer import rotations as rot

    rng = np.random.default_rng(4)
    a, b, p = rng.normal(size=(6, 4)), rng.normal(size=(6, 4)), rng.normal(size=(6, 40, 4))  # joints, frames
    want = rot.multiply(rot.multiply(a[:, None], p), b[:, None])
    got = pq.interleaved(pq.transform(pq.left_matrices(a) @ pq.right_matrices(b), pq.planar(p)))
    assert np.abs(got - want).max() < 1e-13 * np.abs(want).max()


@pytest.mark.parametrize("opts", [dict(names="biped", axes="apose", scale=2.54), dict(axes="random"),
                                  dict(insert_spine=True, root_above=True), "bandai"])
def test_joints_mapped_local_to_local_agree_with_the_world_mapping(walk, ck, bandai_dir, monkeypatch, opts):
    """``onto`` and ``back`` map a joint paired one to one, with its parent paired to its parent, by its
    local rotation between constants (``Rig._onto_plan``), and a joint paired alone by the inverse of
    ``onto``'s constants on its world rotation (``Rig.paired``); the others by world rotations and
    the model's change. The shortcuts are the same mapping: with no source read as one joint alone (so
    no joint is paired), the same clips give the same rotations to rounding. Cases: one to one, every
    bone turned, an extra spine joint and a root above the hips (shared chains), and Bandai-Namco
    (a root above the hips, two spine joints for three, forearms given the training twist)."""
    from msxfer import rotations as rot
    from msxfer.rig import chains, mapping

    f = read_bvh(bandai_dir / "dataset-1_bow_active_001.bvh") if opts == "bandai" else reexpress(walk, **opts)
    rng = np.random.default_rng(0)

    def mapped():
        chains._chain_sources.cache_clear()
        mapping._PLANS.clear()
        rig = checkpoint_rig(f, ck)
        on = rig.onto(f)
        turn = rot.normalize(np.concatenate([np.ones(on.rotations.shape[:2] + (1,)),
                                             0.2 * rng.normal(size=on.rotations.shape[:2] + (3,))], axis=-1))
        out = on.copy(rotations=rot.multiply(on.rotations, turn))  # a change on every joint and frame
        return rig, on, rig.back(f, on, out)

    rig, on, back = mapped()
    assert len(rig._onto_plan()[0]) >= 6 and len(rig.paired()) >= 10  # the shortcuts are taken
    if opts == "bandai":
        assert rig.untwist
    rng = np.random.default_rng(0)
    with monkeypatch.context() as m:
        m.setattr(chains, "_one", lambda joints, k: None)
        rig_w, on_w, back_w = mapped()
        assert not len(rig_w._onto_plan()[0]) and not rig_w.paired()
    chains._chain_sources.cache_clear()
    mapping._PLANS.clear()
    same = lambda q, r: np.abs(np.abs(np.sum(q * r, axis=-1)) - 1.0).max()  # noqa: E731
    assert same(on.rotations, on_w.rotations) < 1e-12
    assert same(back.rotations, back_w.rotations) < 1e-12
    assert np.abs(world_positions(back) - world_positions(back_w)).max() < 1e-9 * rig.axes.height


def test_a_clip_changed_between_onto_and_back_is_read_afresh(walk, ck):
    """The file's forward kinematics that the fit and ``onto`` leave for ``back`` serve only the
    rotations they are of: a clip changed in place in between is mapped back as with nothing kept
    (``back`` lets them go), and a clip mapped in spans of frames is mapped as in one."""
    from msxfer.rig import mapping

    m = reexpress(walk, names="mixamo", axes="apose", scale=7.0)
    rig = checkpoint_rig(m, ck)
    on_ck = rig.onto(m)
    m.rotations[5:9] = m.rotations[40:44]  # in place, after onto
    changed = rig.back(m, on_ck, on_ck)
    assert rig._pose is None
    assert np.array_equal(changed.rotations, rig.back(m, on_ck, on_ck).rotations)
    spans, mapping.SPAN = mapping.SPAN, 100
    try:
        short = rig.onto(m), rig.back(m, on_ck, on_ck)
    finally:
        mapping.SPAN = spans
    assert np.array_equal(short[0].rotations, rig.onto(m).rotations)
    assert np.array_equal(short[1].rotations, changed.rotations)


@pytest.mark.parametrize("content,style_clip", [("angry_13_000.bvh", "childlike_01_000.bvh"),
                                                ("old_01_000.bvh", "proud_05_000.bvh")])
def test_a_reexpressed_clip_is_styled_as_the_clip_itself(xia_dir, ck, content, style_clip):
    """The whole transfer, fill, foot lock and plausibility check included, of a Xia clip and of its
    re-expressions (Mixamo names, A-pose, centimetres; Biped names, a Z-up world, inches), the style
    clip re-expressed too: the joints with roles land where the clip's own transfer puts them to
    float error (measured 2e-6 body heights), the fingers within 1e-3 (measured 4.6e-4 with the
    targets from aligned exemplars, 1.9e-4 with whole-clip statistics: a mapped file keeps its
    fingers as they are, and the clip's own transfer gives them the model's small change). Before, the lock turned a mapped file's knees about its clip's own hinge (0.15 body
    heights apart on a validation transfer) and the check read a Z-up world's up from its Y-up
    rest pose (the first case refused: "sinks 0.105 body heights below the content's floor")."""
    m, s = read_bvh(xia_dir / content), read_bvh(xia_dir / style_clip)
    ref = world_positions(transfer(m, style_from_motions([(s, "s")], ck), ck))
    for opts in (dict(names="mixamo", axes="apose", scale=7.0), dict(names="biped", up="Z", scale=2.54)):
        f = reexpress(m, **opts)
        style = style_from_motions([(reexpress(s, names="biped", up="Z", scale=2.54), "s")], ck)
        out = world_positions(transfer(f, style, ck))
        d = np.linalg.norm(out - to_file(ref, opts.get("up", "Y"), opts["scale"]), axis=-1) / (HEIGHT * opts["scale"])
        roles = sorted(checkpoint_rig(f, ck).roles.mapped())
        assert d[:, roles].max() < 1e-5 and d.max() < 1e-3, (opts, d[:, roles].max(), d.max())


def test_the_check_reads_a_mapped_file_up_its_world_up(xia_dir, ck):
    """A Biped-named clip in a Z-up world whose rest pose stands along +Y: the plausibility figures
    (lean, legs, sink: all measured against up) are the native clip's, read against its world up
    (``Rig.world_axes``), not its rest pose's (read against that, this pair's sink was 0 for 0.089 and
    its legs 15.7 degrees for 43.4)."""
    from msxfer.rig import rest_roles
    from msxfer.rig.plausible import plausibility

    m = read_bvh(xia_dir / "angry_13_000.bvh")
    out = m.copy(rotations=m.rotations[::-1].copy())  # another pose on every frame: figures of some size
    f, f_out = (reexpress(x, names="biped", up="Z", scale=2.54) for x in (m, out))
    rig = checkpoint_rig(f, ck)
    assert rig.axes.up_name() == "+Y" and rig.world_axes.up_name() == "+Z"
    native = plausibility(m, out, *rest_roles(m.skeleton))
    mapped = plausibility(f, f_out, rig.roles, rig.world_axes)
    for k in ("lean_max", "leg_max", "sink", "tilt_max", "move_max"):
        assert mapped[k] == pytest.approx(native[k], abs=1e-6), k
    assert native["sink"] > 0.01 and native["leg_max"] > 5.0  # the figures compared are not all zero
