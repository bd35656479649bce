"""Style offsets: the additive fit, the label-free estimator, the checkpoint field and the training
target (``msxfer.style_offsets``)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import synthetic
from msxfer.checkpoint import load_checkpoint, save_checkpoint
from msxfer.data import ClipDataset, preprocess
from msxfer.model.losses import mpfn_losses
from msxfer.motion import world_positions
from msxfer.style_offsets import fit_offsets, fit_style_map, pool_by_file, shifted_stats, split_vector, stat_vector
from msxfer.training import TrainConfig, Trainer, run_training
from msxfer.pipeline import style_from_bank, style_from_motions, transfer

TINY = dict(steps=2, width=16, heads=2, ff=32)


def _additive(n_per_cell: int = 6, d: int = 12, noise: float = 0.05, seed: int = 0, confound: bool = True):
    """Clips ``f = mu + A[s] + B[c] + noise`` with 4 styles x 3 contents; with ``confound`` the
    cells are unbalanced (style 0 is mostly content 0), so per-style means mix in content."""
    rng = np.random.default_rng(seed)
    A, B, mu = rng.normal(size=(4, d)), 3 * rng.normal(size=(3, d)), rng.normal(size=d)
    A -= A.mean(0)
    style, content = [], []
    for s in range(4):
        for c in range(3):
            n = n_per_cell * (4 if confound and s == c else 1)
            style += [s] * n
            content += [c] * n
    style, content = np.array(style), np.array(content)
    f = mu + A[style] + B[content] + noise * rng.normal(size=(len(style), d))
    return f, style, content, A, B, mu


def test_fit_offsets_recovers_the_style_part_where_per_style_means_do_not():
    f, style, content, A, _, _ = _additive()
    got = fit_offsets(f, style, content, 4)
    assert np.abs(got - A).max() < 0.1
    naive = np.stack([f[style == s].mean(0) for s in range(4)])
    naive -= naive.mean(0)
    assert np.abs(naive - A).max() > 0.5, "the confounded design should defeat plain per-style means"


def test_a_style_absent_from_the_clips_gets_a_zero_offset():
    f, style, content, _, _, _ = _additive()
    keep = style != 2
    got = fit_offsets(f[keep], style[keep], content[keep], 5)
    assert np.all(got[2] == 0) and np.all(got[4] == 0) and np.abs(got[[0, 1, 3]].sum(0)).max() < 1e-9


def _as_stats(f):
    mean, std = split_vector(f)
    return mean, std


def test_style_map_target_swaps_the_style_and_keeps_the_content():
    f, style, content, A, B, mu = _additive(n_per_cell=20, d=16, confound=False)
    names = ["a", "b", "c", "d"]
    rng = np.random.default_rng(1)
    clip = mu + A[0] + B[1] + 0.05 * rng.normal(size=16)  # style 0, action 1
    other = mu + A[3] + B[2] + 0.05 * rng.normal(size=16)  # style 3, action 2
    want = mu + A[3] + B[1]
    for sm in (fit_style_map(*_as_stats(f), style, content, names),  # no action names: additive
               fit_style_map(*_as_stats(f), style, content, names, ["x", "y", "z"])):
        for weights in (sm.named("d"), sm.weights(*_as_stats(other))):
            got = stat_vector(*sm.target(*_as_stats(clip), weights))
            assert np.abs(got - want).max() < 0.3
            assert np.abs(got - other).max() > 1.0, "the style clip's action must not come across"
        # the clip's own weights return its statistics
        got = stat_vector(*sm.target(*_as_stats(clip), sm.weights(*_as_stats(clip))))
        assert np.abs(got - clip).max() < 1e-12


def test_per_action_offsets_follow_the_content_action():
    """An old kick differs from a kick not as an old walk differs from a walk: with an interaction
    term, the target is the style's effect on the content's own action."""
    f, style, content, A, B, mu = _additive(n_per_cell=20, d=16, noise=0.02, confound=False)
    rng = np.random.default_rng(2)
    inter = rng.normal(size=(4, 3, 16))
    inter -= inter.mean(0)  # interaction centred over styles within each action
    f = f + inter[style, content]
    sm = fit_style_map(*_as_stats(f), style, content, ["a", "b", "c", "d"], ["x", "y", "z"])
    clip = mu + A[0] + B[1] + inter[0, 1]
    want = mu + A[3] + B[1] + inter[3, 1]
    got = stat_vector(*sm.target(*_as_stats(clip), sm.named("d")))
    assert np.abs(got - want).max() < 0.3
    additive = fit_style_map(*_as_stats(f), style, content, ["a", "b", "c", "d"])
    assert np.abs(stat_vector(*additive.target(*_as_stats(clip), additive.named("d"))) - want).max() > 0.5


def test_two_styles_are_enough():
    f, style, content, _, _, _ = _additive(confound=False)
    keep = style < 2
    sm = fit_style_map(*_as_stats(f[keep]), style[keep], content[keep], ["a", "b"])
    assert sm.coef.shape == (2, f.shape[1])
    p = [sm.probabilities(x) for x in f[keep]]
    assert np.mean([q.argmax() == s for q, s in zip(p, style[keep])]) > 0.9


def test_pooled_window_statistics_are_the_statistics_of_the_whole_file():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(3, 5, 40)) * rng.uniform(0.5, 2, size=(3, 5, 1)) + rng.normal(size=(3, 5, 1))
    w = z.reshape(3, 5, 4, 10).transpose(0, 2, 1, 3).reshape(12, 5, 10)  # 4 windows per file
    m, sd, first = pool_by_file(w.mean(-1), w.std(-1), np.repeat([2, 0, 1], 4))
    order = [1, 2, 0]  # files sorted by index: file 0 is the second block
    assert np.allclose(m, z.mean(-1)[order]) and np.allclose(sd, z.std(-1)[order])
    assert list(first) == [4, 8, 0]


def test_shifted_stats_moves_mean_and_log_std():
    mean, std = torch.zeros(2, 3, 1), torch.ones(2, 3, 1) * 2
    delta = torch.tensor([[1.0, 2, 3, 0, float(np.log(2)), 0]] * 2)
    m, s = shifted_stats(mean, std, delta)
    assert torch.allclose(m[0, :, 0], torch.tensor([1.0, 2, 3]))
    assert torch.allclose(s[0, :, 0], torch.tensor([2.0, 4, 2]))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny_off")
    synthetic.write_dataset(root / "bvh", frames=64)
    preprocess([root / "bvh"], progress=False).save(root / "tiny.npz")
    return root


def _cfg(steps, **kw):
    return TrainConfig(steps=steps, batch=8, device="cpu", log_every=1, seed=3, style_target="offset",
                       offset_every=2, **kw)


def test_offset_training_uses_the_offsets_as_adain_target(dataset, tmp_path):
    ds = ClipDataset.load(dataset / "tiny.npz")
    trainer = Trainer(ds, tmp_path, _cfg(2), TINY, progress=False)
    trainer.initialise()
    trainer.refit_offsets()
    b = trainer.batch()
    assert "delta" in b and b["delta"].shape == (8, 2 * trainer.model.cfg.flow_channels)
    assert trainer.offsets.shape == (len(ds.style_names), len(ds.content_names) + 1, 2 * trainer.model.cfg.flow_channels)
    with_delta = mpfn_losses(trainer.model, b, trainer.mean, trainer.std, trainer.cfg.weights)
    b.pop("delta")
    without = mpfn_losses(trainer.model, b, trainer.mean, trainer.std, trainer.cfg.weights)
    assert not torch.isclose(with_delta["style"], without["style"])


def test_offset_training_resumes_exactly_and_ships_a_style_map(dataset, tmp_path):
    run_training(dataset / "tiny.npz", tmp_path / "one", _cfg(5), TINY, progress=False)
    run_training(dataset / "tiny.npz", tmp_path / "two", _cfg(3), TINY, progress=False)
    run_training(dataset / "tiny.npz", tmp_path / "two", _cfg(5), None, resume=True, progress=False)
    a, b = (load_checkpoint(tmp_path / n / "model.pt") for n in ("one", "two"))
    sa, sb = a.model.state_dict(), b.model.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a.style_map is not None and set(a.style_map.classes) == set(a.style_names)
    save_checkpoint(a, tmp_path / "again.pt")
    c = load_checkpoint(tmp_path / "again.pt")
    assert np.array_equal(c.style_map.coef, a.style_map.coef) and c.style_map.classes == a.style_map.classes


def test_paper_target_ships_no_style_map(dataset, tmp_path):
    cfg = TrainConfig(steps=2, batch=8, device="cpu", seed=3)
    run_training(dataset / "tiny.npz", tmp_path / "p", cfg, TINY, progress=False)
    assert load_checkpoint(tmp_path / "p" / "model.pt").style_map is None


def test_transfer_with_a_style_map_keeps_identity_and_changes_the_motion(dataset, tmp_path):
    run_training(dataset / "tiny.npz", tmp_path / "r", _cfg(4), TINY, progress=False)
    ck = load_checkpoint(tmp_path / "r" / "model.pt")
    from msxfer.bvh import read_bvh
    files = sorted((dataset / "bvh").rglob("*.bvh"))
    content, style = read_bvh(files[0]), read_bvh(files[-1])
    st = style_from_motions([(style, "style")], ck)
    assert st.weights is not None
    base = world_positions(content)
    go = lambda s, a: transfer(content, s, ck, a, foot_lock=False)  # noqa: E731  (the synthetic body has no legs)
    assert np.abs(world_positions(go(st, 0.0)) - base).max() < 1e-9
    own = style_from_motions([(content, "content")], ck)
    assert np.abs(world_positions(go(own, 1.0)) - base).max() < 1e-3
    bank = style_from_bank(ck.style_names[-1], ck)
    assert bank.weights is not None and bank.weights.max() == 1.0
    assert np.abs(world_positions(go(bank, 1.0)) - base).max() > 1e-3
