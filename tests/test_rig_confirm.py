"""Roles confirmed by the motion's geometry: a zero-length hip joint named like a thigh, above the bone
across the pelvis, does not take the thigh's role; the joint whose distance to the knee never changes does."""
from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

import msxfer
from msxfer.bvh import read_bvh, write_bvh
from msxfer.cli import main
from msxfer.rig import checkpoint_rig, find_roles
from msxfer.rig.confirm import confirm_roles
from msxfer.rig.random_rig import NATIVE, random_rig


@pytest.fixture(scope="module")
def walk(xia_dir):
    m = read_bvh(xia_dir / "neutral_01_000.bvh")
    return m.copy(rotations=m.rotations[:240].copy(), translations=m.translations[:240].copy())


@pytest.fixture(scope="module")
def ck():
    return msxfer.load_checkpoint()


@pytest.mark.parametrize("fix, named, thigh", [
    (dict(hip="insert", names="game"), "Hip_L", "UpperLeg_L"),
    (dict(hip="rename", names="original"), "LeftHip", "LeftUpLeg"),
    (dict(hip="rename", names="blender"), "hip.L", "thigh.L"),
])
def test_the_geometry_overrules_a_thigh_named_hip_joint(walk, ck, fix, named, thigh):
    f, _ = random_rig(walk, 0, fix=NATIVE | fix)
    assert find_roles(f.skeleton).named()["left_upper_leg"] == named  # what the names alone say
    rig = checkpoint_rig(f, ck)
    assert rig.roles.named()["left_upper_leg"] == thigh
    assert rig.overruled["left_upper_leg"] == (named, thigh)
    assert named in [f.skeleton.names[j] for j in rig.roles.chains["left_pelvis"]]


def test_roles_the_names_got_right_are_kept(walk):
    roles = find_roles(walk.skeleton)
    confirmed, overruled = confirm_roles(walk, roles, None, "walk")
    assert overruled == {} and confirmed is roles


def test_a_joint_map_is_never_overruled(walk):
    f, _ = random_rig(walk, 0, fix=NATIVE | dict(hip="rename", names="original"))
    roles = find_roles(f.skeleton, {"left_upper_leg": "LeftHip"})
    _, overruled = confirm_roles(f, roles, {"left_upper_leg": "LeftHip"}, "f")
    assert "left_upper_leg" not in overruled and "right_upper_leg" in overruled


def test_a_still_clip_keeps_the_names(walk):
    f, _ = random_rig(walk, 0, fix=NATIVE | dict(hip="rename", names="original"))
    still = f.copy(rotations=np.repeat(f.rotations[:1], 5, axis=0), translations=np.repeat(f.translations[:1], 5, axis=0))
    _, overruled = confirm_roles(still, find_roles(f.skeleton), None, "still")
    assert overruled == {}


def test_msxfer_skeleton_says_which_names_it_overruled(walk, tmp_path):
    f, _ = random_rig(walk, 0, fix=NATIVE | dict(hip="insert", names="game"))
    write_bvh(tmp_path / "game.bvh", f)
    r = CliRunner().invoke(main, ["skeleton", "--json", str(tmp_path / "game.bvh")])
    assert r.exit_code == 0, r.output
    info = json.loads(r.output)
    assert info["roles"]["left_upper_leg"] == "UpperLeg_L"
    assert info["overruled"]["left_upper_leg"] == {"name": "Hip_L", "geometry": "UpperLeg_L"}
    r = CliRunner().invoke(main, ["skeleton", str(tmp_path / "game.bvh")])
    assert "overruled by the geometry: left_upper_leg is UpperLeg_L, not Hip_L" in r.output


def test_transfer_json_names_the_held_joints_by_the_files_own_names(wild_dir, tmp_path):
    """A file whose head and hands move (the training data's never do): ``transfer --json`` lists the
    joints held as the file names them, the same ones ``msxfer skeleton`` names."""
    from msxfer.rig.reexpress import reexpress

    f = reexpress(read_bvh(wild_dir / "cmu_12_01_walk.bvh"), names="mixamo")
    write_bvh(tmp_path / "mx.bvh", f)
    r = CliRunner().invoke(main, ["transfer", str(tmp_path / "mx.bvh"), "--style", "old", "-o",
                                  str(tmp_path / "out.bvh"), "--json"])
    assert r.exit_code == 0, r.output
    held = json.loads(r.output)["files"][0]["held"]
    assert held and all(h.startswith("mixamorig:") for h in held), held
    s = CliRunner().invoke(main, ["skeleton", "--json", str(tmp_path / "mx.bvh")])
    assert json.loads(s.output)["held"] == held
