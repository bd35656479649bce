"""The panel of judges: each judge learns style from real clips, the worst judge is the minimum,
judges never train on validation or test files, caches are reused or retrained by fingerprint, and
the no-flow baseline is the checkpoint's own pipeline with the flow taken out."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from msxfer.bvh import read_bvh
from msxfer.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from msxfer.evaluation import panel as P
from msxfer.evaluation import representations as R
from msxfer.evaluation import verdicts as V
from msxfer.evaluation.baseline import IdentityFlow, no_flow_checkpoint
from msxfer.evaluation.dataset import load_split
from msxfer.judge import JudgeError
from msxfer.pipeline import style_from_motions, transfer

STYLES = ("angry", "depressed")


@pytest.fixture(scope="module")
def split(xia_dir):
    """Xia's validation split of two styles: every second training file of them, read."""
    s = load_split(xia_dir, styles=STYLES, split="validation")
    s.train = s.train[::2]
    return s, [read_bvh(it.path) for it in s.train]


@pytest.fixture(scope="module")
def judges(split):
    s, motions = split
    return {spec.name: P.train_panel_judge(spec, s.train, motions) for spec in P.PANEL}


def test_panel_has_three_families_and_three_representations_and_no_critic():
    assert len({s.family for s in P.PANEL}) == len({s.representation for s in P.PANEL}) == len(P.PANEL) >= 3
    assert all(s.why for s in P.PANEL)
    names = {s.name for s in P.PANEL} | {P.CONV_NAME}
    assert not any("critic" in n for n in names)


@pytest.mark.parametrize("name", [s.name for s in P.PANEL])
def test_each_judge_reads_real_validation_clips_far_above_chance(judges, split, name):
    s, _ = split
    styles, contents = judges[name].predict([c.motion for c in s.test])
    style_acc = np.mean([p == c.style for p, c in zip(styles, s.test)])
    content_acc = np.mean([p == c.content for p, c in zip(contents, s.test)])
    assert style_acc >= 0.8, (name, style_acc)  # chance: 0.5
    assert content_acc >= 0.5, (name, content_acc)  # chance: about 1 / 6


def test_judges_never_see_validation_or_test_files(xia_dir, split):
    s, _ = split
    train = {it.path.name for it in load_split(xia_dir, split="validation").train}
    validation = {c.name for c in load_split(xia_dir, split="validation").test}
    test = {c.name for c in load_split(xia_dir, split="test").test}
    assert train and validation and test
    assert not train & validation and not train & test and not validation & test
    # both splits' judges train on the same files: one trained panel scores both
    assert train == {it.path.name for it in load_split(xia_dir, split="test").train}


def test_representations_have_fixed_widths_and_see_short_clips(split):
    _, motions = split
    short = min(motions, key=lambda m: m.n_frames)
    for kind, width in (("pose", 4 * 3 * 21), ("rotation", 2 * 4 * 21), ("spectrum", 6 * 21 * len(R.BANDS))):
        w = R.window_vectors(short, kind)
        assert w.shape == (1, width) and np.all(np.isfinite(w)), kind
    with pytest.raises(ValueError, match="unknown representation"):
        R.window_vectors(short, "latent")


def test_rotation_vector_is_axis_times_angle_for_either_sign():
    q = np.array([[np.cos(0.4), 0.0, np.sin(0.4), 0.0], [1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(R.rotation_vector(q), [[0.0, 0.8, 0.0], [0.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(R.rotation_vector(-q), R.rotation_vector(q), atol=1e-12)


@pytest.mark.parametrize("family", ["logistic", "svm", "forest"])
def test_a_feature_constant_in_training_is_not_read(family):
    """A feature that is constant in training to float rounding (scale 1e-17: the rotation judges
    had two) is dropped, so a transfer's rounding noise there (1e-12) does not move any window's
    probabilities; read as standardised, it was 1e5 standard deviations and decided verdicts."""
    from msxfer.evaluation.estimators import WindowClassifier

    rng = np.random.default_rng(0)
    y = np.repeat(np.arange(3), 40)
    x = rng.normal(size=(120, 6)) + y[:, None] * 0.8
    x[:, 5] = 1e-17 * rng.normal(size=120)  # constant, but for rounding
    clf = WindowClassifier(family, 3).fit(x, y)
    test = rng.normal(size=(30, 6)) + np.repeat(np.arange(3), 10)[:, None] * 0.8
    test[:, 5] = 0.0
    noisy = test.copy()
    noisy[:, 5] = 1e-12 * rng.choice([-1.0, 1.0], size=30)
    assert np.abs(clf.proba(noisy) - clf.proba(test)).max() < 1e-9


def test_cache_is_reused_and_retrained_when_the_training_files_change(split, tmp_path):
    s, motions = split
    spec = P.JudgeSpec("tiny", "pose", "logistic")
    path = tmp_path / "tiny.pkl"
    calls = []
    read = lambda: calls.append(1) or motions  # noqa: E731
    first, status = P.load_or_train(spec, path, s.train, read, log=lambda m: None)
    assert status == "trained" and path.is_file() and len(calls) == 1
    again, status = P.load_or_train(spec, path, s.train, read, log=lambda m: None)
    assert status == "reused" and len(calls) == 1 and again.fingerprint == first.fingerprint
    fewer = s.train[1:]
    _, status = P.load_or_train(spec, path, fewer, lambda: motions[1:], log=lambda m: None)
    assert status == "trained"
    _, status = P.load_or_train(replace(spec, seed=1), path, fewer, lambda: motions[1:], log=lambda m: None)
    assert status == "trained"  # the specification is in the fingerprint too
    path.write_bytes(b"not a pickle")
    _, status = P.load_or_train(spec, path, fewer, lambda: motions[1:], log=lambda m: None)
    assert status == "trained"


def test_panel_cache_lives_in_the_user_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MSXFER_CACHE_DIR", str(tmp_path / "cache"))
    path = P.panel_path(tmp_path / "data", P.PANEL[0])
    assert path.parent.parent == tmp_path / "cache" and path.suffix == ".pkl"


def test_judge_refuses_another_skeleton(judges, split):
    _, motions = split
    m = motions[0]
    other = m.copy(skeleton=replace(m.skeleton, names=tuple(f"j{k}" for k in range(m.skeleton.n_joints))))
    with pytest.raises(JudgeError, match="another skeleton"):
        judges[P.PANEL[0].name].predict([other])


def _rows(hits: dict[str, list[bool]], content: dict[str, list[bool]]) -> list[dict]:
    n = len(next(iter(hits.values())))
    return [dict(strength=1.0, target="angry" if k % 2 else "old", content_style="neutral",
                 panel={j: dict(style_hit=hits[j][k], content_hit=content[j][k]) for j in hits}) for k in range(n)]


def test_worst_judge_is_the_minimum_for_style_and_content_separately():
    rows = _rows({"a": [1, 1, 1, 0], "b": [1, 0, 0, 0], "c": [1, 1, 0, 0]},
                 {"a": [1, 0, 0, 0], "b": [1, 1, 1, 1], "c": [1, 1, 1, 0]})
    t = V.strength_table(rows, ["a", "b", "c"], 1.0)
    assert t["worst"]["style_accuracy"] == dict(value=0.25, judge="b")
    assert t["worst"]["content_kept"] == dict(value=0.25, judge="a")
    assert t["judges"]["a"]["style_accuracy"] == 0.75
    assert t["mean_style_accuracy"] == pytest.approx((0.75 + 0.25 + 0.5) / 3)
    # per target style: 'old' rows are k = 0, 2; 'angry' rows k = 1, 3
    assert t["worst"]["per_target_style"]["old"] == dict(value=0.5, judge="b")
    assert t["worst"]["per_target_style"]["angry"]["value"] == 0.0
    h = V.headline([t])[0]
    assert (h["style"], h["style_judge"], h["content"], h["content_judge"]) == (0.25, "b", 0.25, "a")


@pytest.fixture(scope="module")
def shipped():
    return load_checkpoint(DEFAULT_CHECKPOINT)


def test_no_flow_baseline_is_the_identity_with_offsets_of_the_input(shipped, split):
    s, motions = split
    base = no_flow_checkpoint(shipped, s.train, motions)
    assert isinstance(base.model, IdentityFlow) and base.style_map is not None
    assert base.style_map.classes == list(STYLES)  # fitted on the styles it was given
    content, style = s.test[0], next(c for c in s.test if c.style != s.test[0].style)
    st = style_from_motions([(style.motion, style.name)], base)
    assert st.mean.shape == (base.x_norm.mean.shape[0],)  # AdaIN acts on the input features
    same = transfer(content.motion, st, base, 0.0, foot_lock=False)
    np.testing.assert_allclose(same.rotations, content.motion.rotations, atol=1e-9)
    moved = transfer(content.motion, st, base, 1.0)
    assert moved.n_frames == content.motion.n_frames
    assert np.abs(moved.rotations - content.motion.rotations).max() > 1e-3
    own = style_from_motions([(content.motion, content.name)], base)
    ident = transfer(content.motion, own, base, 1.0, foot_lock=False)  # its own style: the identity
    np.testing.assert_allclose(ident.rotations, content.motion.rotations, atol=1e-6)


def test_no_flow_baseline_is_plain_adain_for_a_checkpoint_without_offsets(shipped, split):
    s, _ = split
    base = no_flow_checkpoint(replace(shipped, style_map=None), s.train, None)
    assert isinstance(base.model, IdentityFlow) and base.style_map is None
