"""Checkpoints: one self-describing file, read with weights_only=True, versioned, clear errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

import msxfer
from msxfer.checkpoint import DEFAULT_CHECKPOINT, FORMAT, VERSION, CheckpointError, load_checkpoint, save_checkpoint

KEYS = ("format", "version", "msxfer_version", "model_config", "train_config", "state_dict", "x_norm", "r_norm",
        "skeleton", "fps", "window", "trajectory_joint", "style_names", "style_bank", "step", "data_fingerprint")


@pytest.fixture(scope="module")
def payload():
    return torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=True)


def test_shipped_checkpoint_reads_with_weights_only(payload):
    assert isinstance(payload, dict)
    missing = [k for k in KEYS if k not in payload]
    assert not missing, f"checkpoint lacks {missing}"
    assert payload["format"] == FORMAT and payload["version"] == VERSION
    assert sorted(payload["style_bank"]) == sorted(payload["style_names"])
    assert len(payload["skeleton"]["names"]) == payload["model_config"]["channels"] // 4


def test_shipped_checkpoint_loads_by_default():
    ck = msxfer.load_checkpoint()
    assert ck.path == str(DEFAULT_CHECKPOINT)
    assert ck.skeleton.n_joints == 31 and ck.fps == 30.0 and ck.tj == 0
    assert len(ck.style_names) == 8
    assert not ck.model.training
    for name, (mean, std) in ck.style_bank.items():
        assert mean.shape == std.shape == (ck.config.flow_channels,), name
        assert np.all(np.isfinite(mean)) and np.all(std > 0)


def _save(tmp_path, name, obj):
    path = tmp_path / name
    torch.save(obj, path)
    return path


def test_wrong_format_is_refused(tmp_path, payload):
    path = _save(tmp_path, "other.pt", dict(payload, format="someone-elses-checkpoint"))
    with pytest.raises(CheckpointError, match="other.pt"):
        load_checkpoint(path)


def test_bare_state_dict_is_refused(tmp_path, payload):
    path = _save(tmp_path, "weights.pt", payload["state_dict"])
    with pytest.raises(CheckpointError, match="weights.pt.*not an msxfer checkpoint"):
        load_checkpoint(path)


@pytest.mark.parametrize("version", [0, VERSION + 1, "1", None])
def test_other_version_is_refused(tmp_path, payload, version):
    path = _save(tmp_path, "future.pt", dict(payload, version=version))
    with pytest.raises(CheckpointError, match="future.pt.*version") as e:
        load_checkpoint(path)
    assert str(VERSION) in str(e.value)


def test_text_file_is_refused(tmp_path):
    path = tmp_path / "notes.pt"
    path.write_text("this is not a checkpoint\n")
    with pytest.raises(CheckpointError, match="notes.pt"):
        load_checkpoint(path)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="nowhere.pt"):
        load_checkpoint(tmp_path / "nowhere.pt")


def test_folder_is_refused(tmp_path):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    with pytest.raises(CheckpointError, match="a_folder"):
        load_checkpoint(folder)


class _Evil:
    def __reduce__(self):
        import pathlib

        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def test_a_pickle_that_runs_code_is_refused_and_not_run(tmp_path, payload):
    evil = _Evil()
    evil.marker = str(tmp_path / "pwned")
    path = _save(tmp_path, "evil.pt", dict(payload, extra={"x": evil}))
    with pytest.raises(CheckpointError, match="evil.pt"):
        load_checkpoint(path)
    assert not (tmp_path / "pwned").exists()


def test_weights_that_do_not_fit_the_config_are_refused(tmp_path, payload):
    cfg = dict(payload["model_config"], steps=payload["model_config"]["steps"] + 1)
    path = _save(tmp_path, "mismatch.pt", dict(payload, model_config=cfg))
    with pytest.raises(CheckpointError, match="mismatch.pt"):
        load_checkpoint(path)


def test_save_load_round_trip(tmp_path):
    ck = load_checkpoint()
    path = tmp_path / "sub" / "copy.pt"
    save_checkpoint(ck, path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["copy.pt"], "no temporary file may be left"
    back = load_checkpoint(path)
    a, b = ck.model.state_dict(), back.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    torch.manual_seed(0)
    x, r = torch.randn(2, ck.config.channels, 24), torch.randn(2, ck.config.cond_channels, 24)
    with torch.no_grad():
        assert torch.equal(ck.model(x, r), back.model(x, r))
        z = ck.model(x, r)
        assert torch.equal(ck.model.inverse(z, r), back.model.inverse(z, r))
    assert back.config == ck.config
    assert back.skeleton.names == ck.skeleton.names and np.array_equal(back.skeleton.offsets, ck.skeleton.offsets)
    assert back.skeleton.channels == ck.skeleton.channels
    for n in ("x_norm", "r_norm"):
        assert np.array_equal(getattr(back, n).mean, getattr(ck, n).mean)
        assert np.array_equal(getattr(back, n).std, getattr(ck, n).std)
    assert back.style_names == ck.style_names and back.style_bank.keys() == ck.style_bank.keys()
    for k in ck.style_bank:
        assert np.allclose(back.style_bank[k][0], ck.style_bank[k][0], atol=1e-7)
        assert np.allclose(back.style_bank[k][1], ck.style_bank[k][1], atol=1e-7)
    assert (back.fps, back.window, back.tj, back.step, back.fingerprint) == (ck.fps, ck.window, ck.tj, ck.step,
                                                                             ck.fingerprint)
    assert back.train_config == ck.train_config and back.extra == ck.extra


def test_motion_frames_survive_saving_and_broken_ones_are_refused(tmp_path):
    import copy

    ck = copy.copy(load_checkpoint("xia"))
    assert ck.motion_frames is None  # ``xia`` reads files by their rest pose
    rng = np.random.default_rng(0)
    q = rng.normal(size=(3, 2, 4))
    ck.motion_frames = {j: q[k] / np.linalg.norm(q[k], axis=-1, keepdims=True) for k, j in enumerate((0, 2, 5))}
    save_checkpoint(ck, tmp_path / "mf.pt")
    back = load_checkpoint(tmp_path / "mf.pt")
    assert sorted(back.motion_frames) == [0, 2, 5]
    assert all(np.array_equal(back.motion_frames[j], ck.motion_frames[j]) for j in ck.motion_frames)
    p = torch.load(tmp_path / "mf.pt", weights_only=True)
    p["motion_frames"]["frames"][0][0][0] = float("nan")
    path = _save(tmp_path, "nan.pt", p)
    with pytest.raises(CheckpointError, match="motion frames"):
        load_checkpoint(path)
