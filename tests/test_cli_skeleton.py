"""`msxfer skeleton` and `--joint-map`: thin commands over msxfer.rig."""
from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from msxfer import read_bvh
from msxfer.cli import main


def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_skeleton_reports_roles_axes_and_units(wild_dir):
    r = _invoke("skeleton", "--json", wild_dir / "pymo_AV_8Walk_Meredith.bvh", wild_dir / "xia_angry_13_000.bvh")
    assert r.exit_code == 0, r.output
    pymo, xia = json.loads(r.stdout)
    assert pymo["roles"]["left_forearm"] == "LeftForeArm" and "LeftHandThumb1" in pymo["unmapped"]
    assert (pymo["up"], pymo["units"], pymo["can_style"], pymo["native"]) == ("+Y", "in", True, False)
    assert xia["native"] and xia["fps"] > 119 and xia["frames"] == 140


def test_skeleton_says_why_a_file_cannot_be_styled(wild_dir):
    r = _invoke("skeleton", wild_dir / "ganimator_crab_dance.bvh")
    assert r.exit_code == 1
    assert "cannot style" in r.stdout and "--joint-map" in r.stdout and "Traceback" not in r.output


def test_transfer_with_a_joint_map_and_a_mapped_style(tmp_path, wild_dir):
    """The elephant's Biped names map, but it does not stand: a joint map lets it through, and a
    Bandai-Namco clip serves as the style (both on skeletons other than the checkpoint's)."""
    out = tmp_path / "out.bvh"
    r = _invoke("transfer", wild_dir / "ganimator_elephant_idle1.bvh", wild_dir / "bandai1_bow_active_001.bvh", "-o", out)
    assert r.exit_code != 0 and "not a humanoid" in r.stderr and "Traceback" not in r.output
    jmap = tmp_path / "map.json"
    jmap.write_text(json.dumps({"hips": "Bip01_Pelvis"}))
    r = _invoke("transfer", wild_dir / "ganimator_elephant_idle1.bvh", wild_dir / "bandai1_bow_active_001.bvh",
                "--joint-map", jmap, "-o", out)
    assert r.exit_code == 0, r.output
    content, styled = read_bvh(wild_dir / "ganimator_elephant_idle1.bvh"), read_bvh(out)
    assert styled.n_frames == content.n_frames and np.allclose(styled.translations, content.translations, atol=1e-4)
    jmap.write_text("{not json")
    r = _invoke("skeleton", "--joint-map", jmap, wild_dir / "mixamo_freebvh.bvh")
    assert r.exit_code != 0 and "map.json: not a readable JSON joint map" in r.stderr


def test_an_unreadable_file_among_several_is_reported_and_the_others_still_are(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    from pathlib import Path

    good = Path(__file__).resolve().parents[1] / "examples" / "walk.bvh"
    r = CliRunner().invoke(main, ["skeleton", "--json", str(bad), str(good)])
    assert r.exit_code == 1
    infos = json.loads(r.output)
    assert not infos[0]["can_style"] and str(bad) in infos[0]["reason"]
    assert infos[1]["can_style"] and infos[1]["humanoid"]
    alone = CliRunner().invoke(main, ["skeleton", str(bad)])
    assert alone.exit_code != 0 and "Error:" in alone.output and "bad.bvh" in alone.output


def test_skeleton_names_held_joints_and_the_checkpoint_that_reads_positions(tmp_path, xia_dir):
    """A Xia clip re-expressed on a natural rest pose: ``xia``, which reads the rest pose, holds some
    of its joints and says which checkpoint reads joint positions; that one, the default, holds none."""
    from msxfer.bvh import write_bvh
    from msxfer.rig.random_rig import random_rig

    f, info = random_rig(read_bvh(xia_dir / "neutral_01_000.bvh"), 2, insert_remove=False)
    assert info.drawn["rest"] == "natural"
    path = tmp_path / "natural.bvh"
    write_bvh(path, f)
    rest = json.loads(_invoke("skeleton", "--json", "--checkpoint", "xia", path).stdout)
    assert rest["can_style"] and rest["held"] and "xia-any-rig" in rest["hint"]
    r = _invoke("skeleton", "--checkpoint", "xia", path)
    assert "joints held: a checkpoint that reads joint positions" in r.stdout
    positions = json.loads(_invoke("skeleton", "--json", path).stdout)
    assert positions["can_style"] and positions["held"] == [] and "hint" not in positions
    assert positions["reference"] == "motion"


def test_a_rig_the_rest_pose_reading_refuses_is_styled_by_the_positions_checkpoint(tmp_path, xia_dir):
    """A-pose arms and joint axes rolled about the bones: ``xia`` holds most body joints and refuses,
    naming the checkpoint that reads positions; that one, the default, styles the file."""
    from msxfer.bvh import write_bvh
    from msxfer.rig.random_rig import random_rig

    f, info = random_rig(read_bvh(xia_dir / "neutral_01_000.bvh"), 1, insert_remove=False)
    assert info.drawn["rest"] == "A" and info.drawn["rolls"]
    path, out = tmp_path / "a_pose.bvh", tmp_path / "out.bvh"
    write_bvh(path, f)
    r = _invoke("transfer", path, "--style", "old", "--checkpoint", "xia", "-o", out)
    assert r.exit_code == 1 and "--checkpoint xia-any-rig" in r.stderr and not out.exists()
    assert "Traceback" not in r.output and len(r.stderr.strip().splitlines()) == 1
    r = _invoke("transfer", path, "--style", "old", "-o", out, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["files"][0]["held"] == [] and read_bvh(out).n_frames == f.n_frames
