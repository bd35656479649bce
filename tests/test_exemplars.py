"""Aligned exemplars: the alignment, the moving statistics, the bank's halves and payload, and a
transfer that takes its target from the bank, falls back where it must and keeps every invariant."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from msxfer import exemplars as EX
from msxfer import load_checkpoint, read_bvh
from msxfer.alignment import dtw_match, moving_stats, smooth
from msxfer.checkpoint import from_payload, to_payload
from msxfer.data import Labelled
from msxfer.exemplar_build import bank_files, build_bank
from msxfer.motion import world_positions
from msxfer.pipeline import style_from_bank, transfer


def test_open_ended_alignment_finds_a_stretch_inside_a_longer_sequence():
    t = np.linspace(0, 6 * np.pi, 120)
    b = np.stack([np.sin(t), np.cos(0.7 * t), t / 10], 1)
    a = b[40:70]
    match, cost = dtw_match(a, b, open_ends=True)
    np.testing.assert_allclose(match, np.arange(40, 70))
    assert cost < 1e-6
    full, full_cost = dtw_match(a, b)  # first to first and last to last: it must stretch
    assert full[0] < 40 and full[-1] > 69 and full_cost > 0.01  # rows 0 and 29 take the ends (mean match)


def test_moving_stats_of_a_constant_and_of_a_step():
    z = np.full((2, 30), 3.0)
    mean, std = moving_stats(z, 2.0)
    np.testing.assert_allclose(mean, 3.0)
    np.testing.assert_allclose(std, np.sqrt(1e-5))
    step = np.concatenate([np.zeros(15), np.ones(15)])[None]
    m, s = moving_stats(step, 1.0)
    assert m[0, 0] < 1e-6 and m[0, -1] > 1 - 1e-6 and 0.3 < m[0, 14] < 0.7
    assert s[0, 14] > 0.3 and s[0, 0] < 0.01  # spread only where the step is
    np.testing.assert_allclose(smooth(step, 0.0), step)


def _labelled(names_by_cell: dict) -> list[Labelled]:
    return [Labelled(Path(n), s, c, "train") for (s, c), names in names_by_cell.items() for n in names]


def test_bank_takes_half_of_every_cell_and_the_judges_the_rest():
    items = _labelled({("old", "walk"): [f"old_w{k}.bvh" for k in range(5)],
                       ("old", "kick"): ["old_k0.bvh", "old_k1.bvh"],
                       ("proud", "walk"): [f"proud_w{k}.bvh" for k in range(4)]})
    bank, rest = EX.split_files(items)
    assert {it.path for it in bank}.isdisjoint({it.path for it in rest})
    assert len(bank) + len(rest) == len(items)
    for cell, n in ((("old", "walk"), 5), (("old", "kick"), 2), (("proud", "walk"), 4)):
        got = sum((it.style, it.content) == cell for it in bank)
        assert got in (n // 2, (n + 1) // 2)  # half of the cell, whichever way its odd one falls
    assert EX.split_files(items) == (bank, rest)  # the same on every call


def _exemplar(style, action, seed, t=40, c=6):
    rng = np.random.default_rng(seed)
    return EX.Exemplar(style, action, f"{style}_{seed}.bvh", rng.normal(size=(c, 2 * t)).astype(np.float32),
                       np.cumsum(rng.normal(size=(t, 9)), 0).astype(np.float32))


def test_restyle_is_exact_at_strength_zero_and_an_exemplar_of_the_content_itself_gives_it_back():
    content = _exemplar("old", "walk", 0)
    bank = EX.ExemplarBank([content, _exemplar("old", "walk", 1)])
    z = content.z.astype(np.float64)
    same = EX.restyle(z, content.poses, 30.0, EX.ExemplarBank([content]), "old", None, 1.0)
    np.testing.assert_allclose(same, z, atol=1e-4)
    np.testing.assert_array_equal(EX.restyle(z, content.poses, 30.0, bank, "old", None, 0.0), z)
    other = EX.restyle(z, content.poses, 30.0, EX.ExemplarBank([bank.exemplars[1]]), "old", None, 1.0)
    assert np.abs(other - z).mean() > 0.3  # the check can tell: another performance changes it
    assert EX.restyle(z, content.poses, 30.0, bank, "proud", None, 1.0) is None  # no exemplar of the style


def test_long_contents_are_aligned_in_stretches_that_sum_to_one():
    spans = EX.stretches(400, 96)
    assert spans[0][0] == 0 and spans[-1][1] == 400 and len(spans) > 3
    total = np.zeros(400)
    for (a, b), w in zip(spans, EX.crossfade(400, spans)):
        total[a:b] += w
    np.testing.assert_allclose(total, 1.0)
    assert EX.stretches(120, 96) == [(0, 120)]


def test_a_long_content_is_restyled_stretch_by_stretch_and_exactly_at_strength_zero():
    rng = np.random.default_rng(3)
    long = EX.Exemplar("old", "walk", "long.bvh", rng.normal(size=(6, 1200)).astype(np.float32),
                       np.cumsum(rng.normal(size=(600, 9)), 0).astype(np.float32))  # 20 s of poses at 30 fps
    bank = EX.ExemplarBank([_exemplar("old", "walk", k, t=120) for k in range(3)])
    z = long.z.astype(np.float64)
    out = EX.restyle(z, long.poses, 30.0, bank, "old", None, 1.0)
    assert out.shape == z.shape and np.all(np.isfinite(out)) and np.abs(out - z).mean() > 0.3
    np.testing.assert_array_equal(EX.restyle(z, long.poses, 30.0, bank, "old", None, 0.0), z)


@pytest.fixture(scope="module")
def banked(xia_dir):
    """The shipped checkpoint with a bank of a few walks and runs of two styles, built here."""
    ck = load_checkpoint()
    chosen, _ = bank_files(xia_dir, replace(ck, exemplars=None))
    pick = [it for it in chosen if it.style in ("old", "proud") and it.content in ("walk", "run")][:12]
    bank, skipped = build_bank(ck, pick)
    assert len(bank.exemplars) == len(pick) and not skipped
    return replace(ck, exemplars=bank)


def test_bank_files_are_training_files_only_and_survive_the_checkpoint(xia_dir, banked):
    from msxfer.data import assign_splits, label_files

    items = label_files(xia_dir)
    split = dict(zip((it.path.name for it in items), assign_splits(items)))
    assert all(split[f] == "train" for f in banked.exemplars.files)
    back = from_payload(to_payload(banked)).exemplars
    assert back.files == banked.exemplars.files
    for a, b in zip(back.exemplars, banked.exemplars.exemplars):
        assert (a.style, a.action) == (b.style, b.action)
        assert np.all(np.abs(a.z - b.z) <= 1e-3 * (1 + np.abs(b.z)))  # float16


def test_transfer_from_the_bank_keeps_the_invariants_and_differs_from_the_whole_clip_rule(xia_dir, banked):
    content = read_bvh(xia_dir / "neutral_01_000.bvh")
    style = style_from_bank("old", banked)
    assert style.bank_style == "old"
    out = transfer(content, style, banked, 1.0, name="walk")
    whole = transfer(content, style, replace(banked, exemplars=None), 1.0, name="walk")
    assert out.n_frames == content.n_frames and out.frame_time == content.frame_time
    np.testing.assert_allclose(out.translations[:, 0], content.translations[:, 0])
    np.testing.assert_allclose(np.linalg.norm(out.skeleton.offsets, axis=1),
                               np.linalg.norm(content.skeleton.offsets, axis=1))
    assert np.abs(world_positions(out) - world_positions(whole)).max() > 1.0  # another target
    np.testing.assert_allclose(transfer(content, style, banked, 0.0, name="walk").rotations, content.rotations,
                               atol=1e-6)


def test_no_exemplar_of_the_style_keeps_the_whole_clip_rule_exactly(xia_dir, banked):
    content = read_bvh(xia_dir / "neutral_01_000.bvh")
    style = style_from_bank("angry", banked)  # the bank here holds old and proud only
    assert style.bank_style is None
    out = transfer(content, style, banked, 1.0, name="walk")
    whole = transfer(content, style, replace(banked, exemplars=None), 1.0, name="walk")
    np.testing.assert_array_equal(out.rotations, whole.rotations)


def test_a_style_clip_of_a_bank_style_is_aligned_itself(xia_dir, banked):
    from msxfer.pipeline import style_from_motions

    clip = read_bvh(xia_dir / "old_01_000.bvh")
    st = style_from_motions([(clip, "old_01_000.bvh")], banked)
    assert st.bank_style == "old" and st.own is not None and st.own.action == "walk"
    assert st.own.z.shape[1] >= st.own.poses.shape[0] > 60  # its whole length at the model's 30 fps


def test_evaluate_trains_its_judges_without_the_bank(xia_dir, banked):
    from msxfer.evaluation.dataset import Split
    from msxfer.evaluation.run import judge_split

    items = [Labelled(xia_dir / f, "old", "walk", "train") for f in banked.exemplars.files[:3]]
    items += [Labelled(xia_dir / "old_99_x.bvh", "old", "walk", "train")]
    split = Split(xia_dir, items, [], "test")
    judged, read = judge_split(split, banked, lambda: ["a", "b", "c", "d"])
    assert [it.path.name for it in judged.train] == ["old_99_x.bvh"] and read() == ["d"]
    same, _ = judge_split(split, replace(banked, exemplars=None), lambda: [])
    assert same.train == items


def test_an_implausible_aligned_output_falls_back_to_the_whole_clip_rule(xia_dir, tmp_path):
    """``xia``'s exemplars styled this old kick as proud past the floor (a joint 0.072 body heights
    below it); the whole-clip rule's output is plausible, and that is what is written."""
    from msxfer.batch import Job, StyleRequest, run_jobs
    from msxfer.pipeline import ALIGNED, ImplausibleError, finish, prepare, style_from_motions, stylize

    ck = load_checkpoint("xia")
    content = read_bvh(xia_dir / "old_13_000.bvh")
    proud = sorted(p for p in xia_dir.glob("proud_*.bvh") if p.name in _test_names(xia_dir))[0]
    style = style_from_motions([(read_bvh(proud), proud.name)], ck)
    item = prepare(content, ck, "kick")
    decoded = stylize([item], style, ck, 1.0)[0]
    assert item.target == ALIGNED
    with pytest.raises(ImplausibleError):
        finish(item, decoded, ck)
    out = transfer(content, style, ck, 1.0, name="kick")
    whole = transfer(content, style, replace(ck, exemplars=None), 1.0, name="kick")
    np.testing.assert_array_equal(out.rotations, whole.rotations)
    results = run_jobs([Job(str(xia_dir / "old_13_000.bvh"), str(tmp_path / "out.bvh"))], ck, style, 1.0,
                       progress=False)
    assert results[0].status == "done" and results[0].target.startswith("whole-clip statistics (the aligned")


def _test_names(xia_dir) -> set[str]:
    rows = [r.split("\t") for r in (xia_dir / "MANIFEST.tsv").read_text().splitlines()]
    fi, si = rows[0].index("file"), rows[0].index("aberman_split")
    return {r[fi] for r in rows[1:] if r[si] == "test"}


def test_a_long_clip_given_as_its_own_style_clip_comes_back_as_it_is(xia_dir):
    """Over 6 s, so aligned in stretches, each with its own action estimate: the clip aligns to itself."""
    from msxfer.pipeline import style_from_motions

    ck = load_checkpoint()
    clips = [read_bvh(xia_dir / f"neutral_01_00{k}.bvh") for k in range(3)]
    long = clips[0].copy(rotations=np.concatenate([c.rotations for c in clips]),
                         translations=np.concatenate([c.translations for c in clips]))
    assert long.n_frames * long.frame_time > 6.5
    out = transfer(long, style_from_motions([(long, "own")], ck), ck, 1.0, name="long")
    flip = np.sign(np.sum(out.rotations * long.rotations, axis=-1, keepdims=True))
    assert np.abs(out.rotations - long.rotations * flip).max() < 1e-4
