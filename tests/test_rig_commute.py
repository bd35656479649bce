"""A transfer commutes with re-expression, with a checkpoint that reads files by motion frames: a clip
re-expressed on a random rig
(``msxfer.rig.random_rig``: other rest pose, joint axes and rolls, names, root joint, up axis,
facing, units, channel orders, joints inserted and removed, every joint's world position kept) is styled
as the clip itself is. The output on the re-expressed file, read back by world positions, must agree with
the native output within 1e-3 body heights on every frame when the joint set is the same, within 0.02
where joints were inserted or removed; and the same when the style clip is the re-expressed one. A
refusal must commute too: refused on one side and not on the other is a failure.

The first tests check the generator itself: world positions kept (to float error, or within what an
approximate removal moves), the rest pose it claims, and a BVH round trip."""
from __future__ import annotations

import numpy as np
import pytest

import msxfer
from msxfer.bvh import parse_bvh, read_bvh, write_bvh
from msxfer.bvh.writer import format_bvh
from msxfer.motion import skeleton_height, world_positions
from msxfer.pipeline import TransferError
from msxfer.rig import RigError
from msxfer.rig.random_rig import NATURAL_DEGREES, random_rig

SAME, CHANGED = 1e-3, 0.02  # commutation tolerances, body heights: same joint set / joints inserted or removed
EXACT = 1e-9  # the generator, body heights: float error only
APPROXIMATE = 0.01  # the generator with Neck1 or Spine folded into its child (measured at most 0.0094 on the
# Xia test split: the data's Neck1 and Spine turn by at most 7 and 10 degrees)
BVH = 1e-5  # written as text (6 decimals) and read back
CONTENTS = (("neutral_01_000.bvh", "old"), ("proud_13_000.bvh", "depressed"), ("angry_22_000.bvh", "childlike"))
STYLE_CLIP = "old_01_000.bvh"
FRAMES = 240  # 2 s at 120 fps
GENERATOR_SEEDS = range(20)
SEEDS = range(12)  # seeds 0-5 keep the joint set, 6-11 may insert and remove joints


def _insert_remove(seed: int) -> bool:
    return seed >= 6


def _rig(m, seed: int):
    """``m`` on the random rig of ``seed``, as a file: written as BVH text and read back (so that its
    channel orders and position channels are the file's), and what was drawn."""
    f, info = random_rig(m, seed, insert_remove=_insert_remove(seed))
    return parse_bvh(format_bvh(f), f"seed {seed}"), info


def _crop(m, n: int = FRAMES):
    return m.copy(rotations=m.rotations[:n].copy(), translations=m.translations[:n].copy())


@pytest.fixture(scope="module")
def walk(xia_dir):
    return read_bvh(xia_dir / "neutral_01_000.bvh")


@pytest.fixture(scope="module")
def ck(xia_dir):
    """The shipped checkpoint reading every file by motion frames, fitted here on a fifth of the Xia
    training files (``preprocess --reading motion`` fits them on all): the reading, not the model's
    quality, is what commutes."""
    import copy

    from msxfer.rig import find_roles
    from msxfer.rig.motion_frames import fit_checkpoint_frames

    ck = copy.copy(msxfer.load_checkpoint())
    rows = [r.split("\t") for r in (xia_dir / "MANIFEST.tsv").read_text().splitlines()]
    col = rows[0].index("aberman_split")
    train = [xia_dir / r[0] for r in rows[1:] if r[col] == "train"][::5]
    ck.motion_frames = fit_checkpoint_frames([read_bvh(f) for f in train], find_roles(ck.skeleton))
    return ck


@pytest.fixture(scope="module")
def clips(xia_dir):
    return [_crop(read_bvh(xia_dir / f)) for f, _ in CONTENTS]


@pytest.fixture(scope="module")
def native(ck, clips):
    """Per content: its bank style and its native output."""
    out = []
    for clip, (_, style) in zip(clips, CONTENTS):
        s = msxfer.style_from_bank(style, ck)
        out.append((s, msxfer.transfer(clip, s, ck)))
    return out


@pytest.fixture(scope="module")
def style_clip(xia_dir, ck, clips):
    """The style clip, its native style statistics, and each content's output with it."""
    m = _crop(read_bvh(xia_dir / STYLE_CLIP))
    s = msxfer.style_from_motions([(m, "style clip")], ck)
    return m, s, [msxfer.transfer(c, s, ck) for c in clips]


def _style_clip_failures(ck, clips, style_clip, seed: int) -> tuple[list[str], object]:
    """The style clip re-expressed on the rig of ``seed`` styling every content with ``ck``, against
    the native outputs of ``style_clip`` (a refused native output is None): the failures, and the rig."""
    m, _, outs_native = style_clip
    s, info = _rig(m, seed)
    style, refusal = _outcome(lambda: msxfer.style_from_motions([(s, "style clip")], ck))
    failures = []
    tol = SAME if info.same_joints else CHANGED
    for (file, _), clip, out_native in zip(CONTENTS, clips, outs_native):
        out, why = (None, refusal) if style is None else _outcome(lambda: msxfer.transfer(clip, style, ck))
        _check(failures, f"{file} styled by {STYLE_CLIP} on the rig", out_native, out, why, None, tol,
               _height(clip))
    return failures, info


def _ancestors(parents, j: int) -> list[int]:
    out = []
    while parents[j] >= 0:
        j = int(parents[j])
        out.append(j)
    return out


def _height(m) -> float:
    return skeleton_height(m.skeleton)


# ------------------------------------------------------------------------------------- the generator


@pytest.mark.parametrize("seed", GENERATOR_SEEDS)
@pytest.mark.parametrize("insert_remove", [False, True], ids=["same joints", "insert-remove"])
def test_random_rig_keeps_world_positions(walk, seed, insert_remove):
    f, info = random_rig(walk, seed, insert_remove=insert_remove)
    assert info.same_joints or insert_remove
    back = info.read_back(world_positions(f))
    kept = info.index >= 0
    assert np.isnan(back[:, ~kept]).all() and len(set(info.index[kept])) == kept.sum()
    for j in np.flatnonzero(kept):  # a kept joint's kept parent is still above it
        p = walk.skeleton.parents[j]
        if p >= 0 and kept[p]:
            assert info.index[p] in _ancestors(f.skeleton.parents, info.index[j]), (str(info), walk.skeleton.names[j])
    err = np.linalg.norm(back[:, kept] - world_positions(walk)[:, kept], axis=-1).max() / _height(walk)
    tol = EXACT if info.exact else APPROXIMATE
    assert err <= tol, f"{info}: a kept joint moved {err:.2e} body heights (allowed {tol:g})"
    assert abs(err - info.deviation) <= 1e-12
    if not insert_remove:
        assert kept.all()


@pytest.mark.parametrize("seed", GENERATOR_SEEDS)
def test_random_rig_rest_pose_is_what_it_drew(walk, seed):
    """T: every bone points as the data's does at rest (joint rolls about the bones change nothing);
    natural: every bone turned by at most 30 degrees; A: the arms' bones 45 degrees down, the others kept."""
    f, info = random_rig(walk, seed, insert_remove=False)
    sk, new = walk.skeleton, f.skeleton
    angles, names = [], []
    for j in range(1, sk.n_joints):  # the hips' offset is the root's business
        a, b = sk.offsets[j], new.offsets[info.index[j]]
        if np.linalg.norm(a) < 1e-9:
            assert np.linalg.norm(b) < 1e-9 * info.scale
            continue
        angles.append(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b))))
        names.append(sk.names[j])
    angles = np.array(angles)
    rest = info.drawn["rest"]
    arm = np.array([n.endswith(("ForeArm", "Hand", "HandIndex1")) for n in names])
    if rest == "T":
        assert angles.max() < 1e-9, str(info)
    elif rest == "A":
        assert angles[~arm].max() < 1e-9 and np.allclose(angles[arm], 45.0, rtol=0, atol=1e-9), str(info)
    else:
        assert angles.max() <= NATURAL_DEGREES + 1e-9 and angles.max() > 5.0, str(info)


@pytest.mark.parametrize("seed", GENERATOR_SEEDS)
def test_random_rig_survives_a_bvh_round_trip(tmp_path, walk, seed):
    f, info = random_rig(walk, seed)
    path = tmp_path / "rig.bvh"
    write_bvh(path, f)
    g = read_bvh(path)
    assert g.skeleton.names == f.skeleton.names and np.array_equal(g.skeleton.parents, f.skeleton.parents)
    assert g.skeleton.channels == f.skeleton.channels  # the Euler order of every joint, position channels
    assert np.allclose(g.skeleton.offsets, f.skeleton.offsets, rtol=0, atol=1e-12 * info.scale * _height(walk))
    d = np.linalg.norm(world_positions(g) - world_positions(f), axis=-1).max() / _height(f)
    assert d <= BVH, f"{info}: {d:.2e} body heights after a round trip"


def test_random_rig_is_seeded_and_draws_widely(walk):
    a, b = random_rig(walk, 3), random_rig(walk, 3)
    assert str(a[1]) == str(b[1]) and np.array_equal(a[0].rotations, b[0].rotations)
    drawn = [random_rig(walk, s)[1].drawn for s in range(40)]
    for key in ("rest", "names", "hip", "root", "up", "forward", "scale", "orders", "six", "rolls"):
        assert len({str(d[key]) for d in drawn}) > 1, key
    assert any(d["inserted"] for d in drawn) and any(d["removed"] for d in drawn)


# ------------------------------------------------------------------------------------ the commutation


def _outcome(fn):
    """``(value, None)``, or ``(None, the refusal's message)``."""
    try:
        return fn(), None
    except (TransferError, RigError) as e:
        return None, f"{type(e).__name__}: {e}"


def _disagreement(native_out, out, info, height) -> tuple[float, float, str]:
    """Max and mean over frames and common joints of the distance, in body heights, between the
    native output and ``out`` (on the rig of ``info`` when given, read back), and where the max is."""
    ref = world_positions(native_out)
    got = world_positions(out) if info is None else info.read_back(world_positions(out))
    joints = np.arange(ref.shape[1]) if info is None else np.flatnonzero(info.index >= 0)
    d = np.linalg.norm(got[:, joints] - ref[:, joints], axis=-1) / height
    f, k = np.unravel_index(int(np.argmax(d)), d.shape)
    return float(d.max()), float(d.mean()), f"{native_out.skeleton.names[joints[k]]}, frame {f}"


def _check(failures: list[str], label: str, native_out, out, refusal, info, tol, height) -> None:
    if native_out is None or out is None:
        if (native_out is None) != (out is None):
            failures.append(f"{label}: refused on one side only: {refusal or 'the native clip was refused'}")
        return
    top, mean, where = _disagreement(native_out, out, info, height)
    if not top <= tol:
        failures.append(f"{label}: max {top:.2e} body heights at {where} (tolerance {tol:g}), mean {mean:.1e}")


def _content_failures(ck, clips, native, seed: int, on_rig=None) -> tuple[list[str], list[str]]:
    """Every content re-expressed on the rig of ``seed`` and styled with ``ck``, against its native
    output of ``native``: the failures, and the rigs drawn; ``on_rig(f)`` is called on each file first."""
    failures, rigs = [], []
    for (file, style_name), clip, (style, out_native) in zip(CONTENTS, clips, native):
        f, info = _rig(clip, seed)
        rigs.append(str(info))
        if on_rig is not None:
            on_rig(f)
        out, refusal = _outcome(lambda: msxfer.transfer(f, style, ck))
        tol = SAME if info.same_joints else CHANGED
        _check(failures, f"{file} styled {style_name}", out_native, out, refusal, info, tol, _height(clip))
    return failures, rigs


@pytest.mark.parametrize("seed", SEEDS)
def test_transfer_commutes_with_reexpressing_the_content(ck, clips, native, seed):
    failures, rigs = _content_failures(ck, clips, native, seed)
    assert not failures, f"rig: {rigs[0]} (the rig of the first content)\n" + "\n".join(failures)


@pytest.mark.parametrize("seed", SEEDS)
def test_transfer_commutes_with_reexpressing_the_style_clip(ck, clips, style_clip, seed):
    failures, info = _style_clip_failures(ck, clips, style_clip, seed)
    assert not failures, f"style clip's rig: {info}\n" + "\n".join(failures)


@pytest.mark.parametrize("twist", ["thigh", "upper_arm", "forearm"])
def test_a_twist_joint_along_a_limb_changes_nothing_with_the_foot_lock(ck, clips, native, twist):
    """A twist joint inserted halfway along a bone (identity rotation): the foot lock, which walks the
    leg from the hip to the ankle, reads the thigh through it."""
    from msxfer.rig.random_rig import NATIVE

    clip, (style, out_native) = clips[0], native[0]
    f, info = random_rig(clip, 0, fix=NATIVE | dict(remove=[], twists=[twist], leaf=False, spine_joint=False))
    out = msxfer.transfer(f, style, ck)
    got = info.read_back(world_positions(out))
    kept = ~np.isnan(got[0, :, 0])
    err = np.abs(got[:, kept] - world_positions(out_native)[:, kept]).max() / _height(clip)
    assert err < SAME, f"{twist} twist: {err:.2e} body heights"


# ------------------------------------------------------------------------ the per-frame reading


@pytest.fixture(scope="module")
def ck_per_frame():
    """The shipped checkpoint that reads every file from joint positions on every frame
    (``xia-any-rig``, trained on ``preprocess --reading frames``)."""
    from msxfer.rig.motion_frames import PerFrame

    out = msxfer.load_checkpoint("xia-any-rig")
    assert isinstance(out.motion_frames, PerFrame)
    return out


@pytest.fixture(scope="module")
def native_per_frame(ck_per_frame, clips):
    """Per content: its bank style and its native output with ``ck_per_frame`` (None where refused)."""
    out = []
    for clip, (_, style_name) in zip(clips, CONTENTS):
        style = msxfer.style_from_bank(style_name, ck_per_frame)
        out.append((style, _outcome(lambda: msxfer.transfer(clip, style, ck_per_frame))[0]))
    return out


@pytest.fixture(scope="module")
def style_clip_per_frame(xia_dir, ck_per_frame, clips):
    """``style_clip`` with ``ck_per_frame`` (a refused native output is None)."""
    m = _crop(read_bvh(xia_dir / STYLE_CLIP))
    s = msxfer.style_from_motions([(m, "style clip")], ck_per_frame)
    return m, s, [_outcome(lambda: msxfer.transfer(c, s, ck_per_frame))[0] for c in clips]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_per_frame_reading_commutes_with_reexpressing_the_content(ck_per_frame, clips, native_per_frame, seed):
    from msxfer.rig import checkpoint_rig

    def read_every_frame(f):
        assert checkpoint_rig(f, ck_per_frame).per_frame, "the file is not read on every frame"

    failures, rigs = _content_failures(ck_per_frame, clips, native_per_frame, seed, read_every_frame)
    assert not failures, f"rig: {rigs[0]} (the rig of the first content)\n" + "\n".join(failures)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_per_frame_reading_commutes_with_reexpressing_the_style_clip(ck_per_frame, clips, style_clip_per_frame,
                                                                        seed):
    failures, info = _style_clip_failures(ck_per_frame, clips, style_clip_per_frame, seed)
    assert not failures, f"style clip's rig: {info}\n" + "\n".join(failures)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_per_frame_reading_holds_no_joint_of_a_reexpressed_clip(ck_per_frame, clips, seed):
    """A training-skeleton clip on any rig moves where the training data does: nothing is held,
    where the rest-pose reading of the default checkpoint holds joints on rolled or turned axes."""
    from msxfer.pipeline import held_joints, prepare

    for (file, _), clip in zip(CONTENTS, clips):
        f, info = _rig(clip, seed)
        if not info.same_joints:  # a rig without the toes: the checkpoint's toes are filled, not read
            continue
        held = held_joints(prepare(f, ck_per_frame, file), ck_per_frame)
        assert not held, f"{file} on {info}: held {held}"


def test_the_per_frame_reading_keeps_the_file_at_strength_zero(ck_per_frame, clips):
    """The change goes back as a world change on the file's own rotations: no change, the file."""
    from msxfer.rig import checkpoint_rig

    f, _ = _rig(clips[0], 1)
    rig = checkpoint_rig(f, ck_per_frame)
    on = rig.onto(f)
    back = rig.back(f, on, on)
    assert np.abs(world_positions(back) - world_positions(f)).max() / _height(f) < 1e-9
    assert np.allclose(np.abs(np.sum(back.rotations * f.rotations, axis=-1)), 1.0, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 3])
def test_the_per_frame_reading_reads_a_foot_without_toes_alike_on_any_rig(ck_per_frame, clips, seed):
    """No position shows the turn of a foot with no toe after it, so it is read by where its toe would
    be, a direction fixed in the foot and found once per clip (``motion_frames._virtual_toe``): a clip
    without toes, re-expressed on two rigs (the training skeleton's rest pose and axes, and a natural
    rest pose with its joint axes rolled and the seed's other draws), is styled alike on both, and
    neither holds the foot."""
    from msxfer.pipeline import held_joints, prepare
    from msxfer.rig.random_rig import NATIVE

    clip = clips[0]
    style = msxfer.style_from_bank(CONTENTS[0][1], ck_per_frame)
    plain, info_a = random_rig(clip, seed, fix=NATIVE | dict(remove=["toes"]))
    turned, info_b = random_rig(clip, seed, fix=dict(remove=["toes"], rest="natural", rolls="all"))
    outs = []
    for f, info in ((plain, info_a), (turned, info_b)):
        f = parse_bvh(format_bvh(f), f"seed {seed}")
        assert not held_joints(prepare(f, ck_per_frame, "toeless"), ck_per_frame), str(info)
        outs.append(info.read_back(world_positions(msxfer.transfer(f, style, ck_per_frame))))
    kept = np.flatnonzero(info_a.index >= 0)
    assert np.array_equal(kept, np.flatnonzero(info_b.index >= 0))
    d = np.linalg.norm(outs[0][:, kept] - outs[1][:, kept], axis=-1).max() / _height(clip)
    tol = CHANGED if info_b.drawn["inserted"] else SAME  # the same joints, but for what the rig inserts
    assert d < tol, f"{info_a} / {info_b}: {d:.2e} body heights apart"


def test_the_per_frame_reading_reads_a_leg_without_toes_as_with_them(ck_per_frame, xia_dir):
    """Every foot is read by where its toe would be, a direction fixed in the foot and found once per
    clip (``motion_frames._virtual_toe``), and its leg's hinge with it, whether the file has the toe or
    not: the model reads the thighs, shins and feet of a clip without toes exactly as with them
    (measured: 0 to float32 rounding, where reading the real toe gave 0.007-0.21 per joint and reading
    the foot by its own rotation 0.11-1.19, a kick's raised thigh the worst); only the toes' own
    channels differ (the training mean), and each foot is read on every frame."""
    from msxfer.pipeline import prepare
    from msxfer.rig.random_rig import NATIVE

    names = ck_per_frame.skeleton.names
    legs = [names.index(n) for n in ("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")]
    rows = (4 * np.asarray(legs)[:, None] + np.arange(4)).ravel()
    toes = [names.index(n) for n in ("LeftToeBase", "RightToeBase")]
    others = np.setdiff1d(np.arange(4 * len(names)), (4 * np.asarray(toes)[:, None] + np.arange(4)).ravel())
    for name in ("depressed_22_000.bvh", "strutting_22_000.bvh", "angry_13_000.bvh", "neutral_01_000.bvh"):
        clip = read_bvh(xia_dir / name)
        toeless, _ = random_rig(clip, 0, fix=NATIVE | dict(remove=["toes"]))
        toeless = parse_bvh(format_bvh(toeless), name)
        a, b = prepare(clip, ck_per_frame, name), prepare(toeless, ck_per_frame, name)
        xa, xb = a.x.numpy(), b.x.numpy()
        assert np.abs(xa[rows] - xb[rows]).max() < 1e-4, name
        assert np.abs(xa[others] - xb[others]).max() < 1e-4, name  # the toes alone differ
        feet = [b.rig.roles.joints[f"{s}_foot"] for s in ("left", "right")]
        assert all(f in b.rig.per_frame for f in feet), name


def test_the_per_frame_reading_of_a_long_take_in_blocks_is_the_whole_ones(ck_per_frame, xia_dir, monkeypatch):
    """A take longer than ``motion_frames.WHOLE`` frames is read and mapped back a block of frames at a
    time (memory: a 10-minute take), with the clip's constants and ``_Shape`` from the same frames:
    it is styled as when read whole, to rounding."""
    import msxfer.rig.mapping as mapping
    import msxfer.rig.motion_frames as motion_frames

    for name in ("old_13_000.bvh", "proud_01_000.bvh"):
        clip = read_bvh(xia_dir / name)
        for toeless in (False, True):
            c = clip
            if toeless:
                from msxfer.rig.random_rig import NATIVE

                c = parse_bvh(format_bvh(random_rig(clip, 0, fix=NATIVE | dict(remove=["toes"]))[0]), name)
            style = msxfer.style_from_bank("old", ck_per_frame)
            whole = msxfer.transfer(c, style, ck_per_frame)
            with monkeypatch.context() as m:
                m.setattr(motion_frames, "WHOLE", 40)
                m.setattr(mapping, "SPAN", 48)
                blocks = msxfer.transfer(c, style, ck_per_frame)
            assert c.n_frames > 2 * 48
            np.testing.assert_allclose(np.abs(np.sum(blocks.rotations * whole.rotations, axis=-1)), 1.0, atol=1e-12)
