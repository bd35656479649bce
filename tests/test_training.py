"""The training loop on a tiny synthetic dataset: logs, gradients, resume, seeds, NaN handling, DDP."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import synthetic
from msxfer import training
from msxfer.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from msxfer.data import TRAIN, ClipDataset, preprocess
from msxfer.model import MPFN
from msxfer.model.losses import LossWeights, mpfn_losses
from msxfer.training import TrainConfig, Trainer, TrainError, run_training

TINY = dict(steps=2, width=16, heads=2, ff=32)  # FlowConfig overrides
TERMS = ("content", "style", "triplet", "recon", "quat", "total")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """3 styles x 2 contents x 2 takes of 64 frames at 30 fps: 60 clips of 32 frames."""
    root = tmp_path_factory.mktemp("tiny")
    synthetic.write_dataset(root / "bvh", frames=64)
    path = root / "tiny.npz"
    preprocess([root / "bvh"], progress=False).save(path)
    return path


def _cfg(steps: int = 6, **kw) -> TrainConfig:
    base = dict(steps=steps, batch=8, device="cpu", log_every=1, seed=5)
    base.update(kw)
    return TrainConfig(**base)


def _critic_cfg(steps: int = 6, **kw) -> TrainConfig:
    """The losses on the decoded output (a frozen critic, trained briefly first) switched on."""
    weights = LossWeights(recon=0.0, critic_style=1.0, critic_content=1.0, keep=1.0)
    return _cfg(steps, weights=weights, critic_steps=20, **kw)


def _weights(run: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(run / "model.pt").model.state_dict()


def _all_finite_file(path: Path) -> bool:
    state = torch.load(path, map_location="cpu", weights_only=False)
    weights = state.get("model") or state.get("state_dict")
    return all(torch.isfinite(t).all() for t in weights.values() if t.is_floating_point())


@pytest.fixture(scope="module")
def six_steps(dataset, tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("runs") / "six"
    run_training(dataset, run, _cfg(6), TINY, progress=False)
    return run


def test_log_has_every_loss_term(six_steps):
    lines = [json.loads(s) for s in (six_steps / "log.jsonl").read_text().splitlines()]
    assert [d["step"] for d in lines] == [1, 2, 3, 4, 5, 6]
    for d in lines:
        assert set(d) == set(lines[0])
        for k in TERMS:
            assert k in d and math.isfinite(d[k]), (k, d)
    ck = load_checkpoint(six_steps / "model.pt")
    assert ck.step == 6 and sorted(ck.style_bank) == sorted(synthetic.STYLES)
    assert ck.config.steps == 2 and ck.config.width == 16
    saved = json.loads((six_steps / "config.json").read_text())
    assert saved["model_overrides"] == TINY and saved["train"]["steps"] == 6


def test_every_training_loss_term_has_a_gradient(dataset, tmp_path):
    trainer = Trainer(ClipDataset.load(dataset), tmp_path, _cfg(batch=16), TINY, progress=False)
    trainer.initialise()
    terms = mpfn_losses(trainer.model, trainer.batch(), trainer.mean, trainer.std, LossWeights())
    params = [p for p in trainer.model.parameters() if p.requires_grad]
    assert float(terms["triplet"].detach()) > 0, "the triplet hinge must be active on this batch for the check to mean anything"
    for k in ("content", "style", "triplet", "quat"):
        grads = torch.autograd.grad(terms[k], params, retain_graph=True, allow_unused=True)
        size = sum(float(g.abs().sum()) for g in grads if g is not None)
        assert size > 1e-6, f"loss term {k!r} has no gradient"
    total = sum(w * terms[k] for k, w in LossWeights().to_dict().items() if k in terms)
    assert torch.allclose(total, terms["total"])


def test_critic_loss_terms_are_logged_and_have_a_gradient(dataset, tmp_path):
    cfg = _critic_cfg(batch=16)
    trainer = Trainer(ClipDataset.load(dataset), tmp_path, cfg, TINY, progress=False)
    trainer.initialise()
    trainer.prepare_critic()
    terms = mpfn_losses(trainer.model, trainer.batch(), trainer.mean, trainer.std, cfg.weights, trainer.critic,
                        trainer.mask)
    params = [p for p in trainer.model.parameters() if p.requires_grad]
    for k in ("critic_style", "critic_content", "keep", "content", "style", "quat"):
        grads = torch.autograd.grad(terms[k], params, retain_graph=True, allow_unused=True)
        assert sum(float(g.abs().sum()) for g in grads if g is not None) > 1e-6, f"{k!r} has no gradient"
    assert not any(p.requires_grad for p in trainer.critic.parameters()), "the critic stays frozen"
    run_training(dataset, tmp_path / "run", _critic_cfg(2), TINY, progress=False)
    logged = json.loads((tmp_path / "run" / "log.jsonl").read_text().splitlines()[-1])
    assert {"critic_style", "critic_content", "keep"} <= set(logged)


def test_resume_with_the_critic_continues_exactly(dataset, tmp_path):
    run_training(dataset, tmp_path / "one", _critic_cfg(4), TINY, progress=False)
    run_training(dataset, tmp_path / "two", _critic_cfg(2), TINY, progress=False)
    run_training(dataset, tmp_path / "two", _critic_cfg(4), None, resume=True, progress=False)
    a, b = _weights(tmp_path / "one"), _weights(tmp_path / "two")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_continues_exactly(dataset, six_steps, tmp_path):
    run = tmp_path / "split"
    run_training(dataset, run, _cfg(3), TINY, progress=False)
    assert _weights(run).keys() == _weights(six_steps).keys()
    assert not all(torch.equal(a, b) for a, b in zip(_weights(run).values(), _weights(six_steps).values()))
    out = run_training(dataset, run, _cfg(6), None, resume=True, progress=False)
    assert out["steps"] == 6
    a, b = _weights(six_steps), _weights(run)
    bad = [k for k in a if not torch.equal(a[k], b[k])]
    assert not bad, f"resumed weights differ: {bad[:5]}"
    assert load_checkpoint(run / "model.pt").step == 6
    steps = [json.loads(s)["step"] for s in (run / "log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5, 6]


def test_same_seed_twice_gives_identical_weights_other_seed_does_not(dataset, six_steps, tmp_path):
    run_training(dataset, tmp_path / "again", _cfg(6), TINY, progress=False)
    a, b = _weights(six_steps), _weights(tmp_path / "again")
    assert all(torch.equal(a[k], b[k]) for k in a)
    run_training(dataset, tmp_path / "other", _cfg(6, seed=6), TINY, progress=False)
    c = _weights(tmp_path / "other")
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_an_existing_run_is_not_overwritten(dataset, six_steps):
    before = (six_steps / "model.pt").read_bytes()
    with pytest.raises(TrainError, match="--resume"):
        run_training(dataset, six_steps, _cfg(6), TINY, progress=False)
    assert (six_steps / "model.pt").read_bytes() == before


def _patched_losses(monkeypatch, bad_calls):
    """Make ``mpfn_losses`` return a NaN total on the calls in ``bad_calls`` (1-based); returns the counter."""
    calls = {"n": 0}
    real = training.mpfn_losses

    def fake(*args, **kw):
        calls["n"] += 1
        terms = real(*args, **kw)
        if bad_calls(calls["n"]):
            terms["total"] = terms["total"] * float("nan")
        return terms

    monkeypatch.setattr(training, "mpfn_losses", fake)
    return calls


def test_a_nan_loss_is_skipped(dataset, tmp_path, monkeypatch):
    calls = _patched_losses(monkeypatch, lambda n: n in (2, 3))
    out = run_training(dataset, tmp_path / "run", _cfg(6, max_bad_steps=3), TINY, progress=False)
    assert out["steps"] == 6 and calls["n"] == 8
    lines = [json.loads(s) for s in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [d["step"] for d in lines] == [1, 2, 3, 4, 5, 6]
    assert all(math.isfinite(d["total"]) for d in lines)
    assert all(torch.isfinite(t).all() for t in _weights(tmp_path / "run").values() if t.is_floating_point())


def test_too_many_nan_losses_stop_cleanly(dataset, tmp_path, monkeypatch):
    _patched_losses(monkeypatch, lambda n: n > 2)
    run = tmp_path / "run"
    with pytest.raises(TrainError, match="non-finite"):
        run_training(dataset, run, _cfg(6, max_bad_steps=3), TINY, progress=False)
    assert not (run / "model.pt").exists()
    for f in run.glob("*.pt"):
        assert _all_finite_file(f), f


def test_too_many_nan_losses_leave_the_last_good_weights_they_promise(dataset, tmp_path, monkeypatch):
    _patched_losses(monkeypatch, lambda n: n > 2)
    run = tmp_path / "run"
    with pytest.raises(TrainError, match="last.pt") as e:
        run_training(dataset, run, _cfg(6, max_bad_steps=3), TINY, progress=False)
    assert str(run / "last.pt") in str(e.value)
    assert (run / "last.pt").exists() and _all_finite_file(run / "last.pt")
    assert torch.load(run / "last.pt", weights_only=False)["step"] == 2


class _NanGrad(torch.autograd.Function):
    """Identity forward, NaN backward: a finite loss whose gradient is not."""

    @staticmethod
    def forward(ctx, x):
        return x.clone()

    @staticmethod
    def backward(ctx, g):
        return g * float("nan")


def test_non_finite_weights_are_never_written(dataset, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = training.mpfn_losses

    def fake(*args, **kw):
        calls["n"] += 1
        terms = real(*args, **kw)
        if calls["n"] == 3:
            terms["total"] = _NanGrad.apply(terms["total"])
        return terms

    monkeypatch.setattr(training, "mpfn_losses", fake)
    run = tmp_path / "run"
    with pytest.raises(TrainError, match="non-finite"):
        run_training(dataset, run, _cfg(6, save_every=1), TINY, progress=False)
    assert not (run / "model.pt").exists()
    assert (run / "last.pt").exists() and _all_finite_file(run / "last.pt")
    assert torch.load(run / "last.pt", weights_only=False)["step"] == 2


def test_save_checkpoint_refuses_non_finite_weights(six_steps, tmp_path):
    ck = load_checkpoint(six_steps / "model.pt")
    with torch.no_grad():
        next(ck.model.parameters()).view(-1)[0] = float("inf")
    target = tmp_path / "out" / "bad.pt"
    with pytest.raises(CheckpointError, match="bad.pt"):
        save_checkpoint(ck, target)
    assert not target.exists()
    assert not list(tmp_path.rglob("*.tmp"))


def test_actnorm_init_flag_is_saved_and_a_reloaded_model_does_not_reinitialise(six_steps, dataset):
    ck = load_checkpoint(six_steps / "model.pt")
    state = ck.model.state_dict()
    flags = [k for k in state if k.endswith("actnorm.initialised")]
    assert len(flags) == 2 and all(bool(state[k]) for k in flags)
    ds = ClipDataset.load(dataset)
    x = torch.from_numpy(ds.x_norm.transform(ds.x[:4]).astype(np.float32)) * 5 + 3  # other statistics
    r = torch.from_numpy(ds.r_norm.transform(ds.r[:4]).astype(np.float32))
    before = {k: v.clone() for k, v in ck.model.state_dict().items()}
    ck.model.train()
    with torch.no_grad():
        ck.model(x, r)
    after = ck.model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    # a fresh model does initialise on the same call (so the check can tell)
    fresh = MPFN(ck.config).train()
    bias0 = fresh.steps[0].actnorm.bias.detach().clone()
    with torch.no_grad():
        fresh(x, r)
    assert not torch.equal(bias0, fresh.steps[0].actnorm.bias)


# -- DDP under torchrun ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def ddp_run(dataset):
    run = dataset.parent / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "msxfer", "train", str(dataset), "-o", str(run), "--steps", "3", "--flow-steps", "2",
           "--width", "16", "--batch", "4", "--device", "cpu", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=dataset.parent)
    return run, proc


def test_ddp_two_processes_finish_and_write_model(ddp_run):
    run, proc = ddp_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    ck = load_checkpoint(run / "model.pt")
    assert ck.step == 3 and ck.config.steps == 2 and ck.config.width == 16
    assert json.loads((run / "config.json").read_text())["world_size"] == 2
    assert all(torch.isfinite(t).all() for t in ck.model.state_dict().values() if t.is_floating_point())


def test_ddp_prints_one_result(ddp_run):
    run, proc = ddp_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout)
    assert result["steps"] == 3 and result["checkpoint"] == str(run / "model.pt")


def test_scale_free_separation_trains_and_is_recorded(dataset, tmp_path):
    weights = LossWeights(triplet=1.0, separation="silhouette")
    run_training(dataset, tmp_path / "sil", _cfg(3, weights=weights), TINY, progress=False)
    saved = json.loads((tmp_path / "sil" / "config.json").read_text())
    assert saved["train"]["weights"]["separation"] == "silhouette"
    lines = [json.loads(s) for s in (tmp_path / "sil" / "log.jsonl").read_text().splitlines()]
    assert all(0.0 < d["triplet"] <= 2.0 for d in lines)  # 1 - silhouette lies in [0, 2]
    with pytest.raises(TrainError, match="separation 'cosine'"):
        Trainer(ClipDataset.load(dataset), tmp_path / "bad", _cfg(weights=LossWeights(separation="cosine")), TINY,
                progress=False)


def test_strength_mix_trains_intermediate_strengths(dataset, tmp_path):
    trainer = Trainer(ClipDataset.load(dataset), tmp_path, _critic_cfg(batch=16, strength_mix=0.5), TINY,
                      progress=False)
    trainer.initialise()
    trainer.prepare_critic()
    b = trainer.batch()
    a = b["strength"]
    assert a.shape == (16,) and bool((a[8:] == 1).all()) and bool(((a[:8] >= 0) & (a[:8] < 1)).all())
    terms = mpfn_losses(trainer.model, b, trainer.mean, trainer.std, trainer.cfg.weights, trainer.critic)
    full = mpfn_losses(trainer.model, {k: v for k, v in b.items() if k != "strength"}, trainer.mean, trainer.std,
                       trainer.cfg.weights, trainer.critic)
    assert all(torch.isfinite(v) for v in terms.values())
    # a weaker transfer stays nearer the content: the output moves less from it
    assert terms["keep"].item() < full["keep"].item()
    b["strength"] = torch.zeros(16)  # strength 0: the content itself, nothing to restyle
    zero = mpfn_losses(trainer.model, b, trainer.mean, trainer.std, trainer.cfg.weights, trainer.critic)
    assert zero["style"].item() < 1e-3 and zero["content"].item() < 1e-3
    with pytest.raises(TrainError, match="strength mix"):
        Trainer(ClipDataset.load(dataset), tmp_path / "bad", _cfg(strength_mix=1.5), TINY, progress=False)


def _check_offset_term(dataset, tmp_path, term: str, vector, loss, per_channel: int) -> None:
    """A motion-space term ``term`` (``--w-motion``, ``--w-rhythm``): its style offsets equal an
    independent per-action fit of ``vector`` on the training clips' input features
    (``per_channel`` values per feature channel), the batch's deltas index them, ``loss`` is 0 for the content's own target and
    at strength 0 and positive for another style's, and the term has a gradient, is logged and is
    recorded in ``config.json``; a run without its weight has none of it."""
    from msxfer.style_offsets import fit_action_offsets

    ds = ClipDataset.load(dataset)
    weights = LossWeights(**{term: 1.0})
    trainer = Trainer(ds, tmp_path, _cfg(batch=16, weights=weights), TINY, progress=False)
    offsets = getattr(trainer, f"{term}_offsets")
    train = ds.split == TRAIN
    f = vector(trainer.x[torch.from_numpy(np.flatnonzero(train))]).double().numpy()
    want = fit_action_offsets(f, ds.style[train], ds.content[train], len(ds.style_names), len(ds.content_names))
    assert offsets.shape == (len(ds.style_names), len(ds.content_names) + 1, per_channel * trainer.x.shape[1])
    assert np.allclose(offsets.numpy(), want, atol=1e-5)
    trainer.initialise()
    b = trainer.batch()
    delta = b[f"delta_{term}"]
    assert torch.equal(delta, offsets[b["style_sty"], b["content"]] - offsets[b["style"], b["content"]])
    x = b["x"]
    assert loss(x, x, torch.zeros_like(delta)).item() < 1e-6  # the content is its own target
    assert loss(x, x, delta).item() > 1e-3  # another style's offsets move the target
    assert loss(x, x, delta, torch.zeros(16)).item() < 1e-6  # strength 0: the content's
    terms = mpfn_losses(trainer.model, b, trainer.mean, trainer.std, trainer.cfg.weights)
    params = [p for p in trainer.model.parameters() if p.requires_grad]
    grads = torch.autograd.grad(terms[term], params, allow_unused=True)
    assert sum(float(g.abs().sum()) for g in grads if g is not None) > 1e-6
    run_training(dataset, tmp_path / "run", _cfg(2, weights=weights), TINY, progress=False)
    assert term in json.loads((tmp_path / "run" / "log.jsonl").read_text().splitlines()[-1])
    assert json.loads((tmp_path / "run" / "config.json").read_text())["train"]["weights"][term] == 1.0
    no = Trainer(ds, tmp_path / "no", _cfg(), TINY, progress=False)
    assert getattr(no, f"{term}_offsets") is None and f"delta_{term}" not in no.batch()


def test_motion_style_loss_aims_at_the_inputs_offsets(dataset, tmp_path):
    """``--w-motion``: the decoded output's pose and velocity statistics against the content's moved
    by style offsets fitted on the training clips' input features; logged, with a gradient."""
    from msxfer.model.losses import motion_stat_vector, motion_style_loss

    _check_offset_term(dataset, tmp_path, "motion", motion_stat_vector, motion_style_loss, 4)


def test_rhythm_loss_aims_at_the_inputs_band_offsets(dataset, tmp_path):
    """``--w-rhythm``: the decoded output's log band energies against the content's moved by style
    offsets fitted on the training clips' input features; a pure tone lands in its own band."""
    from msxfer.model.losses import BANDS, band_energy, rhythm_loss

    t = torch.arange(32, dtype=torch.float64)
    tone = torch.stack([torch.cos(2 * np.pi * k * t / 32) for k in (1, 5, 12)])[None]  # bins 1, 5, 12
    e = band_energy(tone).reshape(3, len(BANDS))
    assert e.argmax(dim=1).tolist() == [0, 3, 5]  # (1, 2), (4, 6) and (9, 17)
    assert torch.allclose(band_energy(tone + 3.0).reshape(3, len(BANDS)), e)  # the mean (posture) does not enter
    _check_offset_term(dataset, tmp_path, "rhythm", band_energy, rhythm_loss, len(BANDS))
    assert Trainer(ClipDataset.load(dataset), tmp_path / "r", _cfg(weights=LossWeights(rhythm=1.0)), TINY,
                   progress=False).motion_offsets is None  # one term without the other


def test_hold_roleless_is_recorded_in_the_checkpoint(dataset, tmp_path):
    """``--hold-roleless`` travels with the checkpoint, so transfers hold what training held."""
    run_training(dataset, tmp_path / "held", _cfg(2, hold_roleless=True), TINY, progress=False)
    assert load_checkpoint(tmp_path / "held" / "model.pt").extra["hold_roleless"] is True
    assert json.loads((tmp_path / "held" / "config.json").read_text())["train"]["hold_roleless"] is True
    run_training(dataset, tmp_path / "plain", _cfg(2), TINY, progress=False)
    assert load_checkpoint(tmp_path / "plain" / "model.pt").extra["hold_roleless"] is False


def test_the_style_bank_is_fitted_on_the_clips_as_transfers_read_them(dataset, six_steps, monkeypatch):
    """Transfers read every file's roleless joints through the checkpoint's fill (``rig.fill``), so
    the style bank is fitted on the training clips read that way. The tiny skeleton has no roleless
    joint; its head is made one here, so that a fill exists to read it."""
    import msxfer.rig as rig

    monkeypatch.setattr(rig, "roleless_joints", lambda sk: np.array([2], dtype=np.int64))
    ds = ClipDataset.load(dataset)
    model = load_checkpoint(six_steps / "model.pt").model
    ck = training.make_checkpoint(model, ds, {}, 6)
    assert ck.fill is not None and set(ck.fill.outputs.tolist()) <= {8, 9, 10, 11}
    train = ds.split == TRAIN
    filled = training.style_bank(*training.encode_stats(model, ds, train, fill=ck.fill), ds.style[train],
                                 ds.style_names)
    raw = training.style_bank(*training.encode_stats(model, ds, train), ds.style[train], ds.style_names)
    for name, (mean, std) in ck.style_bank.items():
        assert np.allclose(mean, filled[name][0]) and np.allclose(std, filled[name][1])
    assert any(not np.allclose(ck.style_bank[n][0], raw[n][0]) for n in raw)  # the fill is read
