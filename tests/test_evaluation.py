"""Evaluation: metrics that must fail when broken, one small end-to-end run (2 styles, 8 test
clips, the placeholder checkpoint) and its report, and the ``evaluate`` command."""
from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from msxfer.bvh import read_bvh
from msxfer.checkpoint import DEFAULT_CHECKPOINT
from msxfer.cli import main
from msxfer.data import DataError
from msxfer import load_checkpoint
from msxfer.evaluation import EvalConfig, evaluate, load_split
from msxfer.evaluation import metrics as M
from msxfer.evaluation.dataset import Clip
from msxfer.evaluation.transfers import choose_style_clips

STYLES = ("angry", "depressed")
TEST_IDS = ("01_000", "13_000", "16_000", "22_000")
STRENGTHS = (0.0, 1.0)


def _subset(xia: Path, dst: Path) -> Path:
    """A copy of part of the Xia folder: 4 test clips and every 8th training file of two styles."""
    rows = [line.split("\t") for line in (xia / "MANIFEST.tsv").read_text().splitlines()]
    head = rows[0]
    fi, si, spi = head.index("file"), head.index("style"), head.index("aberman_split")
    keep = [r for r in rows[1:] if r[si] in STYLES]
    train = [r for r in keep if r[spi] == "train"][::8]
    test = [r for r in keep if r[spi] == "test" and r[fi].split("_", 1)[1][:-4] in TEST_IDS]
    dst.mkdir(parents=True)
    for r in train + test:
        shutil.copy(xia / r[fi], dst / r[fi])
    (dst / "MANIFEST.tsv").write_text("\n".join("\t".join(r) for r in [head] + train + test) + "\n")
    return dst


@pytest.fixture(scope="module")
def setup(xia_dir, tmp_path_factory):
    """The subset folder and a copy of the placeholder checkpoint (its judge is cached beside it)."""
    root = tmp_path_factory.mktemp("eval")
    data = _subset(xia_dir, root / "data")
    (root / "ck").mkdir()
    ck = root / "ck" / "xia.pt"
    shutil.copy(DEFAULT_CHECKPOINT, ck)
    return root, data, ck


@pytest.fixture(scope="module")
def run(setup):
    root, data, ck = setup
    out = root / "report"
    result = evaluate(data, out, ck, EvalConfig(strengths=STRENGTHS), progress=False)
    return result, out


# ------------------------------------------------------------------------------------ metrics


def test_silhouette_is_high_for_separated_clusters_and_low_for_shuffled_labels():
    rng = np.random.default_rng(0)
    f = np.concatenate([rng.normal(0, 1, (20, 8)), rng.normal(12, 1, (20, 8))])
    labels = np.array(["a"] * 20 + ["b"] * 20)
    good = M.separation(f, labels)
    bad = M.separation(f, rng.permutation(labels))
    assert good["silhouette"] > 0.8 and good["calinski_harabasz"] > 100
    assert abs(bad["silhouette"]) < 0.1 and bad["calinski_harabasz"] < 5


def test_separation_is_undefined_with_one_label():
    assert M.separation(np.zeros((5, 3)), ["a"] * 5) == {"silhouette": None, "calinski_harabasz": None}


def test_window_vectors_cover_each_clip_a_quarter_window_apart(xia_dir):
    from msxfer import features as feat
    from msxfer.checkpoint import load_checkpoint
    from msxfer.evaluation.run import window_vectors
    from msxfer.evaluation.transfers import clip_stats, style_vector

    ck = load_checkpoint(DEFAULT_CHECKPOINT)
    motion = read_bvh(xia_dir / "old_01_000.bvh")
    long = Clip("long", "angry", "walk", "13", motion)
    short = Clip("short", "old", "walk", "13", replace(motion, rotations=motion.rotations[:80],
                                                      translations=motion.translations[:80]))
    n = feat.resample(motion, ck.fps).n_frames
    assert n > 2 * ck.window and feat.resample(short.motion, ck.fps).n_frames < ck.window
    vecs, labels = window_vectors([long, short], ck)
    assert labels.count("angry") == (n - ck.window) // (ck.window // 4) + 1 and labels.count("old") == 1
    # a clip shorter than a window is one window: its vector is the clip's own f
    assert np.allclose(vecs[-1], style_vector(clip_stats([short], ck)[0]), atol=1e-5)
    assert not np.allclose(vecs[0], vecs[1])


def test_foot_joints_are_found_by_name():
    names = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "r_ankle", "Head")
    assert M.foot_joints(names) == [3, 4, 5]


def test_foot_sliding_measures_a_foot_that_slides_where_it_was_planted():
    fps, t = 30.0, 60
    planted = np.zeros((t, 1, 3))  # on the ground, still
    sliding = planted.copy()
    sliding[:, 0, 0] = np.arange(t) / fps * 2.0  # 2 units / s along x, still on the ground
    slide_c, slide_o, share = M.foot_sliding(planted, sliding, [0], fps, scale=20.0)
    assert slide_c == pytest.approx(0.0, abs=1e-9)
    assert slide_o == pytest.approx(2.0, rel=1e-6)
    assert share == 1.0
    lifted = planted.copy()
    lifted[:, 0, 1] = 5.0 + np.sin(np.arange(t))  # never low: no contact, nothing measured
    lifted[0, 0, 1] = 0.0
    assert M.contact_mask(lifted[:, :, :], fps, 20.0)[1:].sum() == 0


def test_bone_length_error_sees_a_stretched_bone(xia_dir):
    m = read_bvh(xia_dir / "old_01_000.bvh")
    offsets = m.skeleton.offsets.copy()
    offsets[3] *= 1.1
    longer = m.copy(translations=np.where(np.arange(m.skeleton.n_joints)[None, :, None] == 3,
                                          offsets[None], m.translations))
    longer = replace(longer, skeleton=replace(m.skeleton, offsets=offsets))
    from msxfer.motion import world_positions

    pos, pos_l = world_positions(m), world_positions(longer)
    assert M.bone_length_error(m, m, pos, pos) < 1e-9
    assert M.bone_length_error(longer, m, pos_l, pos) == pytest.approx(0.1 * np.linalg.norm(offsets[3] / 1.1))


def test_input_features_of_a_foreign_skeleton_are_read_through_the_mapping(xia_dir):
    """The style separation's input features of a clip on another skeleton (Mixamo names, A-pose,
    centimetres: re-expressed exactly) are those of the clip itself: read on the checkpoint's
    skeleton, as transfers read it (they were read on the file's own, and ``evaluate`` stopped)."""
    from msxfer.checkpoint import load_checkpoint
    from msxfer.evaluation.run import _input_vector
    from msxfer.rig.reexpress import reexpress

    from msxfer.rig import body_joints

    ck = load_checkpoint(None)
    m = read_bvh(xia_dir / "old_01_000.bvh")
    native = _input_vector(Clip("old_01_000.bvh", "old", "walk", "01", m), ck)
    f = reexpress(m, names="mixamo", axes="apose", scale=7.0)
    foreign = _input_vector(Clip("f.bvh", "old", "walk", "01", f), ck)
    # the joints with roles (the fingers, which the re-expressed file lacks, take the training mean)
    body = np.repeat(np.isin(np.arange(ck.skeleton.n_joints), sorted(body_joints(ck.skeleton))), 4)
    assert native.shape == foreign.shape and np.abs(foreign - native)[np.tile(body, 2)].max() < 1e-6


def test_quaternion_norm_error_sees_a_non_unit_quaternion(xia_dir):
    m = read_bvh(xia_dir / "old_01_000.bvh")
    assert M.quat_norm_error(m) < 1e-12
    bad = m.copy()
    bad.rotations[5, 2] *= 1.01
    assert M.quat_norm_error(bad) == pytest.approx(0.01, rel=1e-6)


def test_content_consistency_distance_sums_joints_and_averages_frames():
    a = np.random.default_rng(0).normal(size=(50, 21, 3))
    assert M.cc_distance(a, a) == 0.0
    assert M.cc_distance(a, a + np.array([0.0, 0.5, 0.0])) == pytest.approx(21 * 0.5)


def test_style_clips_have_another_content_and_are_chosen_deterministically():
    clips = [Clip(f"{s}_{c}", s, "walk" if c == "01" else c, c, None) for s in "abc" for c in ("01", "13", "16")]
    pick = choose_style_clips(clips, seed=0)
    assert pick == choose_style_clips(clips, seed=0)
    assert len(pick) == len(clips) * 3
    for (i, s), j in pick.items():
        assert clips[j].style == s and clips[j].content_id != clips[i].content_id


def test_the_split_needs_two_test_styles(setup):
    _, data, _ = setup
    with pytest.raises(DataError, match="at least 2 styles"):
        load_split(data, styles=(STYLES[0],))


# ------------------------------------------------------------------------------- end to end


def test_invariants_hold_on_every_transfer(run):
    t = run[0]["transfer"]
    assert t["transfers"] == 8 * len(STYLES) * len(STRENGTHS)
    assert t["frame_count_consistency"] == 1.0
    assert t["bvh_roundtrip"] == 1.0
    assert t["identity_error_max"] < 1e-3
    assert t["bone_length_error_max"] < 1e-9
    assert t["quat_norm_error_max"] < 1e-9


def test_strength_zero_scores_as_the_copy_baseline(run):
    t = run[0]["transfer"]
    zero = next(p for p in t["per_strength"] if p["strength"] == 0.0)
    assert zero["style_accuracy"] == t["baseline"]["style_accuracy"] == pytest.approx(1 / len(STYLES))
    assert zero["content_kept"] == t["baseline"]["content_kept"]
    assert zero["style_dist_output"] == pytest.approx(zero["style_dist_content"], rel=1e-4)
    assert zero["foot_slide_output"] == pytest.approx(zero["foot_slide_content"], rel=1e-6)


def test_content_consistency_counts_every_same_style_pair(run):
    cc = run[0]["content_consistency"]
    assert cc["pairs_same"] + cc["pairs_different"] == len(STYLES) * 4 * 4
    assert cc["pairs_same"] >= 8  # every clip with itself, at least
    assert cc["joints"].startswith("21 joints")
    assert cc["same_content"] < cc["different_content"]


def test_report_files_exist_and_parse(run):
    result, out = run
    report = json.loads((out / "report.json").read_text())
    assert report["format"] == "msxfer-evaluation" and report["version"] == 1
    assert report["judge"]["status"] == "trained" and 0 <= report["judge"]["style_accuracy"] <= 1
    assert report["style_separation"]["latent"]["silhouette"] is not None
    windows = report["style_separation"]["latent_windows"]
    assert windows["points"] > report["style_separation"]["clips"] and windows["silhouette"] is not None
    md = (out / "report.md").read_text()
    assert "| strength |" in md and "![t-SNE](tsne.png)" in md and "(curves_1.png)" in md
    assert "(sheet_1.png)" in md
    assert "foot sliding at strength 1: output / content (foot lock on)" in md and report["transfer"]["foot_lock"]
    sheets = [c["sheet"] for c in report["figures"]["curves"]]
    for png in ["tsne.png"] + [c["file"] for c in report["figures"]["curves"]] + sheets:
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    with Image.open(out / sheets[0]) as im:  # three rows: content, output, style clip
        assert im.size[1] == 3 * 200
    assert len(report["figures"]["curves"]) == 2
    tsv = (out / "transfers.tsv").read_text().splitlines()
    # the checkpoint's, the whole-clip rule's (a checkpoint with an exemplar bank), the no-flow
    # baseline's, then the ceiling's (strength 1, pairs with a same-action clip)
    models = 3 if "whole_clip" in result["panel"] else 2
    assert len(tsv) == 1 + models * result["transfer"]["transfers"] + result["panel"]["ceiling_pairs"]


def test_the_judges_never_train_on_the_checkpoints_exemplars(run, setup):
    result, _ = run
    bank = set(load_checkpoint(setup[2]).exemplars.files)
    train = {it.path.name for it in load_split(setup[1]).train}
    data = result["data"]
    assert data["exemplar_files"] == len(train & bank) > 0
    assert data["judge_training_files"] == len(train - bank) > 0
    assert "whole_clip" in result["panel"] and result["panel"]["ceiling_share"]["checkpoint"]["pairs"] > 0


# ------------------------------------------------------------------------------------ the CLI


def test_cli_prints_a_table_and_reuses_the_judge(run, setup, tmp_path):
    root, data, ck = setup
    # Half the test clips, the same training files: the judge cached by ``run`` applies.
    small = tmp_path / "data"
    shutil.copytree(data, small)
    for p in small.glob("*_1[36]_000.bvh"):
        p.unlink()
    res = CliRunner().invoke(main, ["evaluate", str(small), "-o", str(tmp_path / "r"), "--checkpoint", str(ck),
                                    "--strengths", "1"])
    assert res.exit_code == 0, res.output
    assert "msxfer evaluate" in res.stdout and "strength 1: worst judge's style / content kept" in res.stdout
    assert "judge: reusing" in res.stderr
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    # the conv net's cache is keyed by the checkpoint and the training files (not their folder)
    assert report["judge"]["status"] == "reused"
    assert [p["strength"] for p in report["transfer"]["per_strength"]] == [1.0]
    assert report["data"]["test_clips"] == 4


def test_report_leads_with_the_worst_judge_of_the_panel(run):
    result, out = run
    panel = result["panel"]
    assert [j["name"] for j in panel["judges"]][0] == "conv-net" and len(panel["judges"]) >= 4
    for tables, heads in ((panel["model"], panel["headline"]), (panel["no_flow"], panel["no_flow_headline"])):
        for t, h in zip(tables, heads):
            styles = [v["style_accuracy"] for v in t["judges"].values()]
            assert h["style"] == min(styles) and t["judges"][h["style_judge"]]["style_accuracy"] == h["style"]
    md = (out / "report.md").read_text()
    summary = md[md.index("## Summary"):md.index("## Panel of judges")]
    assert summary.index("worst judge") < summary.index("conv-net judge ceiling")
    assert "no flow: AdaIN on the input features (baseline)" in md
    # the invariants' ceiling: at strength 1 only, for the pairs that have a same-action clip of the style
    assert [t["strength"] for t in panel["ceiling"]] == [1.0] and panel["ceiling_pairs"] >= 2
    assert panel["ceiling_headline"][0]["style"] == min(
        v["style_accuracy"] for v in panel["ceiling"][0]["judges"].values())
    assert "ceiling: a real clip of the style on the content's timing" in md
    tsv = (out / "transfers.tsv").read_text().splitlines()
    assert "style:spectrum-svm" in tsv[0].split("\t")


def test_cli_scores_the_validation_split_with_judges_trained_without_it(run, setup, tmp_path, xia_dir):
    root, data, ck = setup
    res = CliRunner().invoke(main, ["evaluate", str(data), "-o", str(tmp_path / "v"), "--checkpoint", str(ck),
                                    "--strengths", "1", "--split", "validation"])
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "v" / "report.json").read_text())
    assert report["data"]["evaluated_split"] == "validation" and report["panel"]["split"] == "validation"
    validation = {c.name for c in load_split(data, split="validation").test}
    test = {c.name for c in load_split(data).test}
    assert report["data"]["test_clips"] == len(validation) > 0 and not validation & test
    # the same judges as the test split's run: trained on the training files proper, reused
    assert {j["status"] for j in report["panel"]["judges"]} == {"reused"}
    train = {it.path.name for it in load_split(data, split="validation").train}
    assert not train & (validation | test)
    judged = train - set(load_checkpoint(ck).exemplars.files)  # never the checkpoint's exemplars
    assert {j["trained"]["clips"] for j in report["panel"]["judges"]} == {len(judged)} and len(judged) < len(train)


@pytest.mark.parametrize("case", ["missing", "unlabelled", "empty", "strengths"])
def test_cli_bad_input_gives_one_error_line(case, setup, tmp_path):
    _, data, ck = setup
    folder = tmp_path / "in"
    folder.mkdir()
    strengths = "1"
    if case == "missing":
        folder = tmp_path / "no-such-folder"
    elif case == "unlabelled":
        shutil.copy(next(data.glob("*.bvh")), folder / "take one.bvh")
    elif case == "strengths":
        folder, strengths = data, "1,strong"
    res = CliRunner().invoke(main, ["evaluate", str(folder), "-o", str(tmp_path / "r"), "--checkpoint", str(ck),
                                    "--strengths", strengths])
    assert res.exit_code != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.stderr
    assert "Traceback" not in res.output
