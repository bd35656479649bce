"""An output is styled with the body plausible, or refused: ``msxfer.rig.plausible`` and the gate in
``pipeline.finish`` (one error line, nothing written, a miss for every judge in an evaluation)."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from msxfer import rotations as rot
from msxfer.bvh import read_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.cli import main
from msxfer.evaluation.transfers import judge_rows
from msxfer.pipeline import ImplausibleError, style_from_bank, transfer
from msxfer.rig import rest_roles
from msxfer.rig.plausible import LIMITS, plausibility, problems

WALK = Path(__file__).resolve().parents[1] / "examples" / "walk.bvh"  # written by examples/make_examples.py


@pytest.fixture(scope="module")
def walk():
    m = read_bvh(WALK)
    return m.copy(rotations=m.rotations[:120], translations=m.translations[:120])


def _bent(m, degrees: float, joint: str = "LowerBack"):
    """``m`` with ``joint`` turned forward (about the body's left axis, +X on Xia) by ``degrees``."""
    j = m.skeleton.names.index(joint)
    turn = rot.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(degrees))
    r = m.rotations.copy()
    r[:, j] = rot.multiply(np.broadcast_to(turn, r[:, j].shape), r[:, j])
    return m.copy(rotations=r)


def test_a_torso_tipped_over_or_sunk_is_implausible_and_one_that_stands_up_is_not(walk):
    roles, axes = rest_roles(walk.skeleton)
    assert problems(plausibility(walk, walk, roles, axes)) == []
    tipped = plausibility(walk, _bent(walk, 90.0), roles, axes)
    assert tipped["lean_max"] > LIMITS["lean_max"] and tipped["tilt_max"] > 75
    assert [p for p in problems(tipped) if "leans" in p]
    # an old, bent content whose output stands up straight: the torso turns far from the content's,
    # but leans less than it does, so the body is plausible (only leaning further is bounded)
    bent = _bent(walk, 70.0)
    upright = plausibility(bent, walk, roles, axes)
    assert upright["tilt_max"] > 60 and upright["lean_max"] < 5 and problems(upright) == []
    sunk = walk.copy(translations=walk.translations.copy())
    sunk.translations[:, 0] -= np.asarray(axes.up) * 0.1 * axes.height  # the whole body 0.1 heights down
    f = plausibility(walk, sunk, roles, axes)
    assert f["sink"] == pytest.approx(0.1, rel=1e-6) and [p for p in problems(f) if "sinks" in p]
    assert problems(dict(f, lean_max=float("nan")))  # not a number: not plausible


def test_figures_do_not_depend_on_the_block_of_frames(walk, monkeypatch):
    from msxfer.rig import plausible

    roles, axes = rest_roles(walk.skeleton)
    out = _bent(walk, 30.0)
    out.translations[::7, 0] -= 0.01 * axes.height * np.asarray(axes.up)
    whole = plausibility(walk, out, roles, axes)
    monkeypatch.setattr(plausible, "BLOCK", 17)  # a 10-minute take is measured in blocks
    assert plausibility(walk, out, roles, axes) == pytest.approx(whole, rel=1e-12, abs=1e-12)


def test_many_pairs_measured_together_give_each_pair_its_own_figures(walk, monkeypatch):
    from msxfer.rig import plausible

    roles, axes = rest_roles(walk.skeleton)
    short = walk.copy(rotations=walk.rotations[:50], translations=walk.translations[:50])
    sunk = short.copy()
    sunk.translations[:, 0] -= 0.1 * axes.height * np.asarray(axes.up)
    pairs = [(walk, _bent(walk, 30.0)), (short, sunk), (walk, walk), (short, _bent(short, 80.0))]
    alone = [plausibility(c, o, roles, axes) for c, o in pairs]
    for block in (plausible.BLOCK, 37):  # all in one pass; and pieces of clips across passes
        monkeypatch.setattr(plausible, "BLOCK", block)
        together = plausible.plausibility_many(pairs, roles, axes)
        assert together == [pytest.approx(a, rel=1e-12, abs=1e-12) for a in alone]
    assert [bool(problems(f)) for f in alone] == [False, True, False, True]
    half = plausible.plausibility_many(pairs[:2], roles, axes, heights=[None, 0.5 * axes.height])
    assert half[1]["sink"] == pytest.approx(2 * alone[1]["sink"]) and half[0] == pytest.approx(alone[0])


def test_a_120_fps_take_is_read_every_second_frame_with_nearly_the_same_figures(walk, monkeypatch):
    """``CHECK_FPS``: a 120 fps take is measured on every second frame (the odd frames are not read),
    and a change as smooth as the model's gives the figures of every frame."""
    from msxfer.rig import plausible

    roles, axes = rest_roles(walk.skeleton)
    assert walk.fps == pytest.approx(120.0) and plausible._step(walk) == 2
    odd = _bent(walk, 40.0)
    odd.rotations[1::2] = _bent(walk, 70.0).rotations[1::2]
    smooth = _bent(walk, 40.0)
    sampled = [plausibility(walk, o, roles, axes) for o in (odd, smooth)]
    monkeypatch.setattr(plausible, "CHECK_FPS", float("inf"))  # every frame
    every = [plausibility(walk, o, roles, axes) for o in (odd, smooth)]
    assert sampled[0]["lean_max"] < every[0]["lean_max"] - 20.0  # the odd frames: read only now
    for k in ("lean_max", "leg_max"):
        assert sampled[1][k] == pytest.approx(every[1][k], abs=1.0)
    assert sampled[1]["sink"] == pytest.approx(every[1]["sink"], abs=0.005)


def test_a_group_is_checked_at_once_and_each_output_gets_its_own_verdict(walk):
    from msxfer.pipeline import implausible_many

    items = [SimpleNamespace(rig=None, content=walk, name=n) for n in ("a.bvh", "b.bvh", "c.bvh")]
    verdicts = implausible_many(items, [walk, _bent(walk, 90.0), _bent(walk, 20.0)])
    assert verdicts[0] is None and verdicts[2] is None
    assert isinstance(verdicts[1], ImplausibleError) and str(verdicts[1]).startswith("b.bvh: the styled body")
    assert implausible_many([], []) == []


def test_transfer_refuses_an_implausible_output_and_names_the_file(walk):
    ck = load_checkpoint(None)
    old = style_from_bank("old", ck)
    roles, axes = rest_roles(walk.skeleton)
    assert problems(plausibility(walk, transfer(walk, old, ck, 1.0), roles, axes)) == []
    with pytest.raises(ImplausibleError, match=r"^walk\.bvh: the styled body is not plausible, nothing was written: "
                                               r"the torso leans [\d.]+ degrees further"):
        transfer(walk, old, ck, 3.0, "walk.bvh")
    raw = transfer(walk, old, ck, 3.0, "walk.bvh", check=False)  # the model's own output, for measuring
    assert plausibility(walk, raw, roles, axes)["lean_max"] > LIMITS["lean_max"]


def test_cli_refusal_is_one_line_and_keeps_what_the_user_had(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "had.bvh").write_text("mine")
    for args in (["-o", "new.bvh"], ["-o", "had.bvh", "--force"]):
        r = CliRunner().invoke(main, ["transfer", str(WALK), "--style", "old", "--strength", "3", *args])
        assert r.exit_code == 1 and isinstance(r.exception, SystemExit) and "Traceback" not in r.output
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "walk.bvh" in lines[0] and "not plausible" in lines[0], r.output
    assert not (tmp_path / "new.bvh").exists() and (tmp_path / "had.bvh").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["had.bvh"]  # no temporary file left


def test_batch_refusal_fails_that_file_alone(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "walk.bvh").write_bytes(WALK.read_bytes())
    (tmp_path / "in" / "run.bvh").write_bytes((WALK.parent / "run.bvh").read_bytes())
    r = CliRunner().invoke(main, ["transfer", "in", "--style", "old", "--strength", "3", "-o", "out", "--json"])
    import json

    rep = json.loads(r.stdout)
    failed = [f for f in rep["files"] if f["status"] == "failed"]
    assert failed and all("not plausible" in f["error"] for f in failed) and r.exit_code == 1
    written = {p.name for p in (tmp_path / "out").glob("*.bvh")} if (tmp_path / "out").exists() else set()
    assert written == {Path(f["output"]).name for f in rep["files"] if f["status"] == "done"}


def test_a_refused_transfer_is_a_miss_for_every_judge():
    judge = SimpleNamespace(predict=lambda outs: (["old"] * len(outs), ["walk"] * len(outs)),
                            content_names=("walk",))
    rows = [dict(target="old", content_label="walk", refused=False), dict(target="old", content_label="walk", refused=True)]
    judge_rows(SimpleNamespace(name="j", judge=judge), [None, None], rows, first=True)
    assert [r["panel"]["j"]["style_hit"] for r in rows] == [True, False]
    assert [r["panel"]["j"]["content_hit"] for r in rows] == [True, False]
    assert [r["style_hit"] for r in rows] == [True, False]
