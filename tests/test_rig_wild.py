"""Every humanoid file in ../shared/data/wild styled with --style old and with a Xia clip as the
style: invariants kept, body plausible (msxfer.rig.plausible), change visible; non-humanoids refused.

With ``MSXFER_CHECKPOINT`` naming another checkpoint, each output is either styled within the
transfer's own plausibility limits or refused in one clear error; the shipped default must style
every file, and within the tighter bounds below."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msxfer import rotations as rot
from msxfer.bvh import read_bvh, write_bvh
from msxfer.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint, shipped_checkpoints
from msxfer.rig import RigError, checkpoint_rig, find_axes, find_roles
from msxfer.rig.plausible import plausibility, problems
from msxfer.pipeline import ImplausibleError, TransferError, min_frames, style_from_bank, style_from_motions, transfer

WILD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "wild"  # as conftest.SHARED
NOT_HUMANOID = ("ganimator_crab_dance.bvh", "ganimator_elephant_idle1.bvh", "fairmotion_sinusoidal.bvh",
                "bvh_anim_simple.bvh", "derived_bom_crlf.bvh", "derived_ZPosition_case.bvh",
                "pybvh_full_precision_frame_time.bvh", "pybvh_rotation_first_root.bvh")
MALFORMED = ("broken_head_double_offset.bvh",)
MOSTLY_UNSEEN = ("dme_demo_3d_2_raw.bvh",)  # another model's output: 17 of 25 body joints outside the data
MAX_FRAMES = 360  # long takes are cut (in memory) to keep the suite quick
# bounds a little above what the checkpoint does to the Xia test clips themselves (every 4th test clip,
# styled old and with the proud clip, the targets from aligned exemplars: torso up to 48 degrees, a joint
# up to 0.766 body heights from the content's, 0.055 body heights below its floor)
TILT, MOVE, SINK, CHANGE = 65.0, 0.8, 0.07, 0.002


def _files() -> list[str]:
    if not WILD.is_dir():
        return []
    return sorted(p.name for p in WILD.glob("*.bvh") if p.name not in NOT_HUMANOID + MALFORMED)


@pytest.fixture(scope="module", params=[None, "xia-any-rig"], ids=["default", "any-rig"])
def setup(request, wild_dir, xia_dir):
    """The default checkpoint (``$MSXFER_CHECKPOINT`` or the shipped ``xia``), and the shipped one that
    reads every file from joint positions."""
    ck = load_checkpoint(request.param)
    styles = {"old": style_from_bank("old", ck),
              "xia clip": style_from_motions([(read_bvh(xia_dir / "proud_01_000.bvh"), "proud_01_000.bvh")], ck)}
    return ck, styles


def _cut(m):
    return m if m.n_frames <= MAX_FRAMES else m.copy(rotations=m.rotations[:MAX_FRAMES],
                                                     translations=m.translations[:MAX_FRAMES])


def _shipped(ck) -> bool:
    return Path(ck.path).resolve() in (DEFAULT_CHECKPOINT.resolve(), shipped_checkpoints()["xia-any-rig"].resolve())


def _styled_or_refused(content, style, ck, name):
    """The transfer at strength 1, or None where a checkpoint other than the shipped default
    refuses it as implausible (in one line naming the file)."""
    try:
        return transfer(content, style, ck, 1.0, name)
    except ImplausibleError as e:
        assert not _shipped(ck), str(e)  # the shipped default styles every humanoid file
        assert str(e).startswith(f"{name}: the styled body is not plausible, nothing was written: ")
        return None


def _facing(m, rig) -> np.ndarray:
    """``(T, 4)`` the heading the transfer keeps: of the hips, about the file's up axis."""
    return rot.heading(m.rotations[:, 0]) if rig is None else rig.facing(m)


@pytest.mark.parametrize("file", _files())
def test_wild_humanoid_is_styled_plausibly(setup, tmp_path, file):
    ck, styles = setup
    content = _cut(read_bvh(WILD / file))
    rig = checkpoint_rig(content, ck, None, file)  # a humanoid is never refused for its skeleton
    roles = rig.roles if rig else find_roles(content.skeleton)
    axes = rig.world_axes if rig else find_axes(roles)  # as the plausibility gate reads it: the takes' up
    if content.n_frames * ck.fps / content.fps < min_frames(ck) + 1:  # 0 to 2 frames: refused, one line
        with pytest.raises(TransferError, match=f"{file}: too short"):
            transfer(content, styles["old"], ck, 1.0, file)
        return
    if file in MOSTLY_UNSEEN and ck.motion_frames is None:  # read from positions, it moves as the data does
        with pytest.raises(TransferError, match=r"of 25 body joints move where .* nothing was written"):
            transfer(content, styles["old"], ck, 1.0, file)
        return
    shipped = _shipped(ck)
    out = None
    for label, style in styles.items():
        out = _styled_or_refused(content, style, ck, file)
        if out is None:
            continue
        assert out.n_frames == content.n_frames and out.skeleton == content.skeleton
        assert np.array_equal(out.translations, content.translations)  # root path and bone lengths
        assert np.all(np.isfinite(out.rotations)) and np.allclose(np.linalg.norm(out.rotations, axis=-1), 1.0)
        assert np.abs(_facing(out, rig) - _facing(content, rig)).max() < 1e-6, label
        f = plausibility(content, out, roles, axes)
        assert not problems(f), (label, f)
        if shipped:
            assert f["tilt_max"] < TILT and f["move_max"] < MOVE and f["sink"] < SINK, (label, f)
        if label == "old":
            assert f["change"] > CHANGE, f
    if out is None:
        return
    path = tmp_path / "out.bvh"
    write_bvh(path, out)
    text, original = path.read_text(), (WILD / file).read_text(encoding="utf-8-sig")
    assert text.split("MOTION")[0].split() == original.split("MOTION")[0].split()


@pytest.mark.parametrize("file", ["ganimator_crab_dance.bvh", "ganimator_elephant_idle1.bvh"])
def test_wild_non_humanoid_is_refused(setup, file):
    ck, styles = setup
    with pytest.raises(RigError, match="not a humanoid skeleton.*--joint-map"):
        transfer(read_bvh(WILD / file), styles["old"], ck, 1.0, file)


def test_strength_zero_and_own_style_are_the_identity_on_a_mapped_file(setup, wild_dir):
    ck, _ = setup
    content = _cut(read_bvh(wild_dir / "mixamo_gangnam_style.bvh"))
    own = style_from_motions([(content, "own")], ck)
    # strength 0 runs no flow and returns the content to rounding; the clip's own style goes through
    # AdaIN and the flow's float32 round trip (about 1e-6 per quaternion component)
    for strength, style, tol in ((0.0, style_from_bank("old", ck), 1e-12), (1.0, own, 1e-5)):
        out = transfer(content, style, ck, strength, "m")
        assert np.abs(out.rotations - content.rotations * np.sign(
            np.sum(out.rotations * content.rotations, axis=-1, keepdims=True))).max() < tol


def test_bandai_namco_clips_are_styled_and_lend_their_style(setup, bandai_dir, xia_dir):
    """The Xia checkpoint styles Bandai-Namco clips (22 joints, 6 channels each,
    a root on the floor, a rest pose with every bone along one axis), and a Bandai clip of a style
    the checkpoint never saw (giant) is a style clip for a Xia walk."""
    ck, styles = setup
    walk = read_bvh(xia_dir / "neutral_01_000.bvh")
    xia_roles = find_roles(walk.skeleton)
    for name in ("dataset-1_walk_giant_001.bvh", "dataset-1_walk-back_feminine_001.bvh"):
        clip = read_bvh(bandai_dir / name)
        rig = checkpoint_rig(clip, ck, None, name)
        out = _styled_or_refused(clip, styles["old"], ck, name)
        if out is not None:
            assert np.array_equal(out.translations, clip.translations)
            f = plausibility(clip, out, rig.roles, rig.world_axes)
            assert not problems(f) and f["change"] > CHANGE, f
            assert not _shipped(ck) or (f["tilt_max"] < TILT and f["move_max"] < MOVE and f["sink"] < SINK), f
        styled = _styled_or_refused(walk, style_from_motions([(clip, name)], ck), ck, "walk")
        if styled is not None:
            g = plausibility(walk, styled, xia_roles, find_axes(xia_roles))
            assert not problems(g) and g["change"] > CHANGE, g
            assert not _shipped(ck) or (g["tilt_max"] < TILT and g["move_max"] < MOVE), g
