"""Skeletons that lack parts are styled: no head joint, no hands, no neck, no toes, no arms (each made
from the shipped Xia walk, written with ``write_bvh`` and read back), with each of the three readings
(the default's from joint positions on every frame, motion frames per clip, the rest pose). Each output
keeps every invariant, the style acts on
the body that is there as it does on the whole skeleton, and ``find_roles`` says what is missing;
only a skeleton without two legs and a spine is refused, in one clear error."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from msxfer import rotations as rot
from msxfer.bvh import read_bvh, write_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.motion import Motion, Skeleton, forward_kinematics, world_positions
from msxfer.pipeline import style_from_bank, transfer
from msxfer.rig import RigError, checkpoint_rig, find_axes, find_roles
from msxfer.rig.motion_frames import fit_checkpoint_frames
from msxfer.rig.random_rig import _drop, _subtree
from msxfer.rig.report import describe
from msxfer.rig.roles import CHAINS

WALK = Path(__file__).resolve().parents[1] / "examples" / "walk.bvh"
FRAMES = 240  # two seconds at 120 fps
CHANGE = 1e-3  # the least mean joint displacement of a styled output, body heights


def _dropped(m: Motion, names: list[str]) -> Motion:
    """``m`` without the joints ``names`` and everything below them."""
    sk = m.skeleton
    gone = {k for n in names for k in _subtree(sk.parents, sk.index(n))}
    return _drop(m, np.zeros(sk.n_joints), gone)[0]


def _folded(m: Motion, names: list[str]) -> Motion:
    """``m`` without the joints ``names``, each folded into its children: a child takes the joint's
    rotation times its own, and the two offsets summed (as ``reexpress`` folds a neck: the world
    positions of the joints below move a little, a body that never had the joint)."""
    for name in names:
        sk = m.skeleton
        r = sk.index(name)
        parents, offs = sk.parents.copy(), sk.offsets.copy()
        rots = m.rotations.copy()
        for k in np.flatnonzero(sk.parents == r):
            parents[k] = sk.parents[r]
            rots[:, k] = rot.multiply(m.rotations[:, r], m.rotations[:, k])
            offs[k] = sk.offsets[r] + sk.offsets[k]
        trans = np.broadcast_to(offs, m.translations.shape).copy()
        trans[:, 0] = m.translations[:, 0]
        m = _drop(Motion(Skeleton(sk.names, parents, offs, sk.channels), rots, trans, m.frame_time),
                  np.zeros(sk.n_joints), {r})[0]
    return m


LACKING = {  # name: (how the skeleton is made from the walk's, the roles it then lacks)
    "no head": (lambda m: _dropped(m, ["Head"]), ["head"]),
    "no hands": (lambda m: _dropped(m, ["LeftHand", "RightHand"]), ["left_hand", "right_hand"]),
    "no neck": (lambda m: _folded(m, ["Neck", "Neck1"]), ["neck"]),
    "no toes": (lambda m: _dropped(m, ["LeftToeBase", "RightToeBase"]), ["left_toe", "right_toe"]),
    "no arms": (lambda m: _dropped(m, ["LeftShoulder", "RightShoulder"]),
                [f"{s}_{r}" for s in ("left", "right") for r in ("shoulder", "upper_arm", "forearm", "hand")]),
}
# how close a skeleton's styled output stays to the whole skeleton's, on the joints both have, as a
# share of the style's own change (measured: 0.02-0.05; the neck folded into the head moves the head
# and the neck's motion onto one joint, a body the model reads otherwise: 0.4-0.5)
CLOSE = {"no head": 0.25, "no hands": 0.25, "no toes": 0.25, "no arms": 0.25, "no neck": 0.8}


@pytest.fixture(scope="module")
def shipped():
    return load_checkpoint(None)


@pytest.fixture(scope="module", params=["per frame", "motion frames", "rest pose"])
def ck(request, shipped):
    """The three readings of a file: the default checkpoint's, from joint positions on every frame
    (``xia-any-rig``); ``xia`` with motion frames (one constant per clip, those of the two example
    clips on the checkpoint's side); and ``xia`` by the files' rest poses."""
    if request.param == "per frame":
        return load_checkpoint("xia-any-rig")
    rest = load_checkpoint("xia")
    if request.param == "rest pose":
        return rest
    clips = [read_bvh(WALK.parent / f) for f in ("walk.bvh", "run.bvh")]
    return dataclasses.replace(rest, motion_frames=fit_checkpoint_frames(clips, find_roles(rest.skeleton)))


@pytest.fixture(scope="module")
def walk():
    m = read_bvh(WALK)
    return m.copy(rotations=m.rotations[:FRAMES], translations=m.translations[:FRAMES])


@pytest.fixture(scope="module")
def lacking(walk, tmp_path_factory):
    """Per name of ``LACKING`` the walk on that skeleton, as a file holds it (written, read back)."""
    out = {}
    for name, (make, _) in LACKING.items():
        path = tmp_path_factory.mktemp("parts") / f"{name.replace(' ', '_')}.bvh"
        write_bvh(path, make(walk))
        out[name] = read_bvh(path)
    return out


@pytest.fixture(scope="module")
def styled_whole(walk, ck):
    return world_positions(transfer(walk, style_from_bank("old", ck), ck, 1.0, "walk"))


def _height(m: Motion) -> float:
    return find_axes(find_roles(m.skeleton)).height


@pytest.mark.parametrize("name", list(LACKING))
def test_roles_say_what_is_missing(lacking, name):
    m = lacking[name]
    roles = find_roles(m.skeleton, name=name)
    assert roles.missing() == LACKING[name][1] and not roles.stand_ins
    chains = {role.replace("shoulder", "clavicle") for role in roles.missing()}
    assert all(not roles.chains[c] for c in chains) and all(roles.chains[c] for c, *_ in CHAINS if c not in chains
                                                            and c not in ("neck", "head"))
    assert find_roles(read_bvh(WALK).skeleton).missing() == []


def test_skeleton_report_names_the_missing_roles(lacking, shipped):
    info = describe(lacking["no head"], shipped.skeleton, None, "no_head.bvh")
    assert info["humanoid"] and info["missing"] == ["head"] and info["stand_ins"] == {}
    assert info["roles"]["chest"] == "Spine1" and "head" not in info["roles"]
    assert describe(read_bvh(WALK), shipped.skeleton)["missing"] == []


def test_the_top_of_the_torso_stands_in_for_a_head_by_another_name(walk):
    """A head joint no name tells (``Skull``) is the top of the torso, above a neck: it takes the
    head's role. The top of a neck with no head above it ends the neck."""
    sk = walk.skeleton
    skull = Skeleton(tuple("Skull" if n == "Head" else n for n in sk.names), sk.parents, sk.offsets, sk.channels)
    roles = find_roles(skull)
    assert roles.named()["head"] == "Skull" and roles.stand_ins == {"head": sk.index("Head")}
    assert roles.missing() == ["head"]
    no_head = find_roles(_dropped(walk, ["Head"]).skeleton)
    assert [no_head.skeleton.names[j] for j in no_head.chains["neck"]] == ["Neck", "Neck1"]
    assert no_head.skeleton.names[no_head.top()] == "Neck1"


@pytest.mark.parametrize("name", list(LACKING))
def test_a_skeleton_lacking_parts_is_styled_keeping_every_invariant(lacking, ck, styled_whole, walk, name):
    content = lacking[name]
    style = style_from_bank("old", ck)
    out = transfer(content, style, ck, 1.0, name)
    sk, so = content.skeleton, out.skeleton
    assert so.names == sk.names and np.array_equal(so.parents, sk.parents)
    assert np.array_equal(so.offsets, sk.offsets) and so.channels == sk.channels
    assert out.n_frames == content.n_frames and out.frame_time == content.frame_time
    assert np.array_equal(out.translations, content.translations)  # the root's path and every bone kept
    assert np.all(np.isfinite(out.rotations))
    assert np.abs(np.linalg.norm(out.rotations, axis=-1) - 1.0).max() < 1e-9
    height = _height(content)
    pc, po = world_positions(content), world_positions(out)
    change = np.linalg.norm(po - pc, axis=-1).mean() / height
    assert change > CHANGE, change  # the style acts
    # on the body that is there as on the whole skeleton
    whole = [walk.skeleton.names.index(n) for n in sk.names]
    apart = np.linalg.norm(po - styled_whole[:, whole], axis=-1).mean() / height
    assert apart < CLOSE[name] * change, (apart, change)
    zero = transfer(content, style, ck, 0.0, name)
    assert np.abs(np.abs(np.sum(zero.rotations * content.rotations, axis=-1)) - 1.0).max() < 1e-9
    assert np.array_equal(zero.translations, content.translations)


@pytest.mark.parametrize("name", ["no head", "no hands", "no toes"])
def test_the_mapping_of_a_skeleton_lacking_parts_is_the_whole_ones(lacking, ck, walk, name):
    """On the checkpoint's skeleton, each joint the file has is posed as the whole skeleton poses it
    (a foot with no toe is not pointed down its shin, a forearm with no hand not bent by the elbow's
    mean: measured within 2 degrees), within a few degrees."""
    content = lacking[name]
    rig_whole, rig = checkpoint_rig(walk, ck), checkpoint_rig(content, ck)
    whole = walk if rig_whole is None else rig_whole.onto(walk)
    g_whole, g = (forward_kinematics(m)[0] for m in (whole, rig.onto(content)))
    ends = {j for chain in ("head", "left_hand", "right_hand", "left_toe", "right_toe") for j in rig.roles.chains[chain]}
    by_mean = 0
    for c, f in sorted(rig._sources()[0].items()):
        rel = rot.multiply(rot.conjugate(g_whole[:, c]), g[:, c])
        mean_read = rig.per_frame is not None and f is not None and f not in rig.per_frame and f not in ends
        if mean_read:  # no position of this file reads it (a forearm without a hand): read
            # by its own rotation, its clip mean the training mean; so it moves as the whole one does,
            # but for one constant turn (measured: 0.15-0.4 degrees from it; the turn itself 5-6 degrees)
            rel = rot.multiply(rel, rot.conjugate(rot.normalize(np.where(rel[:, :1] < 0, -rel, rel).mean(0))))
            by_mean += 1
        cos = np.abs(rel[:, 0]).clip(0.0, 1.0)
        off = np.degrees(2 * np.arccos(cos)).mean()
        # every foot is read by where its toe would be (``motion_frames._virtual_toe``), with its toe or
        # without: the per-frame reading of a leg without a toe is the whole one's
        exact = rig.per_frame is not None and name == "no toes"
        limit = 2.0 if mean_read else 1e-4 if exact else 5.0  # measured: 3e-7 degrees, the BVH text's precision
        assert off < limit, (name, ck.skeleton.names[c], off)
    # the top of the neck without a head, both arms' upper arm and forearm without hands
    assert by_mean == (0 if rig.per_frame is None else {"no head": 1, "no hands": 4, "no toes": 0}[name])


@pytest.mark.parametrize("make,says", [
    (lambda m: _dropped(m, ["RightUpLeg"]), "no joint found for the right foot"),
    (lambda m: _dropped(m, ["LeftUpLeg", "RightUpLeg"]), "no joint found for the left foot, right foot"),
    (lambda m: _dropped(m, ["LowerBack"]), "no spine above the hips (Hips)"),
])
def test_only_a_skeleton_without_two_legs_and_a_spine_is_refused(walk, shipped, make, says):
    m = make(walk)
    for call in (lambda: find_roles(m.skeleton, name="odd.bvh"),
                 lambda: transfer(m, style_from_bank("old", shipped), shipped, 1.0, "odd.bvh")):
        with pytest.raises(RigError) as e:
            call()
        msg = str(e.value)
        assert msg.startswith("odd.bvh: not a humanoid skeleton") and says in msg, msg
        assert "--joint-map" in msg and "\n" not in msg


def test_msxfer_skeleton_says_what_is_missing(lacking, tmp_path):
    from click.testing import CliRunner

    from msxfer.cli import main

    write_bvh(tmp_path / "no_hands.bvh", lacking["no hands"])
    r = CliRunner().invoke(main, ["skeleton", str(tmp_path / "no_hands.bvh")])
    assert r.exit_code == 0, r.output
    assert "missing: left hand, right hand (styled without)" in r.output and "can style" in r.output
