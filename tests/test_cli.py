"""The command line: version, help, styles, single-file transfers, and one-line errors for bad inputs."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import msxfer
import synthetic
from msxfer import read_bvh
from msxfer.cli import main

CONTENT = "neutral_18_000.bvh"  # 79 frames
STYLE = "old_22_000.bvh"


@pytest.fixture
def work(tmp_path, xia_dir, monkeypatch) -> Path:
    shutil.copy(xia_dir / CONTENT, tmp_path / "walk.bvh")
    shutil.copy(xia_dir / STYLE, tmp_path / "style.bvh")
    (tmp_path / "out").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def _one_error_line(r, *fragments):
    assert r.exit_code != 0
    assert isinstance(r.exception, SystemExit), r.exception
    assert "Traceback" not in r.output
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("Error: ")
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert r.stdout.strip() == ""


def test_version():
    r = _invoke("--version")
    assert r.exit_code == 0 and msxfer.__version__ in r.stdout and "msxfer" in r.stdout


def test_version_in_a_real_process():
    proc = subprocess.run([sys.executable, "-m", "msxfer", "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"msxfer, version {msxfer.__version__}"


def test_a_real_process_ends_at_once_with_its_output_whole_and_its_exit_status(tmp_path):
    """``cli.entry`` ends the process without the interpreter's teardown once torch is loaded: every
    byte printed still arrives, the written file is whole, and a failure still exits 1."""
    walk = Path(__file__).resolve().parents[1] / "examples" / "walk.bvh"
    out = tmp_path / "old.bvh"
    cmd = [sys.executable, "-m", "msxfer", "transfer", str(walk), "--style", "old", "-o", str(out)]
    proc = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)  # the whole JSON, flushed before the exit
    assert report["done"] == 1 and msxfer.read_bvh(out).n_frames == msxfer.read_bvh(walk).n_frames
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)  # exists, no --force
    assert again.returncode == 1 and again.stderr.strip().startswith("Error: ") and "exists" in again.stderr
    bad = subprocess.run(cmd[:-4] + ["--style", "no-such-style", "-o", str(tmp_path / "x.bvh")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.bvh").exists()


def test_every_subcommand_has_help():
    assert {"preprocess", "train", "transfer", "styles"} <= set(main.commands)
    for name in main.commands:
        r = _invoke(name, "--help")
        assert r.exit_code == 0, name
        assert r.stdout.startswith(f"Usage: main {name}") or f"{name} [OPTIONS]" in r.stdout, name
        assert len(r.stdout.splitlines()) > 3, name
    assert _invoke("--help").exit_code == 0


def test_styles_lists_the_checkpoint_styles():
    ck = msxfer.load_checkpoint()
    r = _invoke("styles")
    assert r.exit_code == 0
    assert r.stdout.splitlines() == ck.style_names
    info = json.loads(_invoke("styles", "--json").stdout)
    assert info["styles"] == ck.style_names and info["joints"] == 31 and info["fps"] == 30.0
    assert _invoke("transfer", "--list-styles").stdout.splitlines() == ck.style_names


def test_transfer_single_file(work):
    r = _invoke("transfer", "walk.bvh", "style.bvh", "-o", "out/styled.bvh")
    assert r.exit_code == 0, r.output
    assert "out/styled.bvh" in r.stdout and "79 frames" in r.stdout
    out, src = read_bvh(work / "out" / "styled.bvh"), read_bvh(work / "walk.bvh")
    assert out.n_frames == src.n_frames and out.skeleton.names == src.skeleton.names
    assert sorted(p.name for p in (work / "out").iterdir()) == ["styled.bvh"]


def test_no_foot_lock_gives_the_models_output_as_it_is(work):
    import msxfer

    (work / "takes").mkdir()
    for name in ("walk.bvh", "run.bvh"):
        shutil.copy(work / "walk.bvh", work / "takes" / name)
    for jobs in ("1", "2"):  # in this process and in worker processes
        assert _invoke("transfer", "takes", "style.bvh", "-o", f"out/{jobs}", "--jobs", jobs).exit_code == 0
        assert _invoke("transfer", "takes", "style.bvh", "-o", f"free{jobs}", "--no-foot-lock", "--jobs", jobs,
                       ).exit_code == 0
    ck = msxfer.load_checkpoint()
    content = read_bvh(work / "walk.bvh")
    free = msxfer.transfer(content, msxfer.style_from_motions([(read_bvh(work / "style.bvh"), "s")], ck), ck,
                           foot_lock=False)
    pos = msxfer.world_positions
    for jobs in ("1", "2"):
        locked, unlocked = read_bvh(work / "out" / jobs / "walk.bvh"), read_bvh(work / f"free{jobs}" / "walk.bvh")
        assert np.abs(pos(unlocked) - pos(free)).max() < 1e-3  # file units, as written
        assert np.abs(pos(locked) - pos(unlocked)).max() > 0.1


def test_transfer_into_an_existing_folder_and_new_subfolder(work):
    assert _invoke("transfer", "walk.bvh", "style.bvh", "-o", "out").exit_code == 0
    assert (work / "out" / "walk.bvh").is_file()
    assert _invoke("transfer", "walk.bvh", "style.bvh", "-o", "new/deeper/w.bvh").exit_code == 0
    assert (work / "new" / "deeper" / "w.bvh").is_file()


def test_transfer_with_a_named_style_and_a_strength(work):
    r = _invoke("transfer", "walk.bvh", "--style", "proud", "--strength", "0.5", "-o", "out/p.bvh", "--json")
    assert r.exit_code == 0
    rep = json.loads(r.stdout)
    assert rep["done"] == 1 and rep["files"][0]["frames"] == 79


def test_unknown_style_name_is_one_line_listing_the_known_ones(work):
    r = _invoke("transfer", "walk.bvh", "--style", "sleepy", "-o", "out/x.bvh")
    _one_error_line(r, "sleepy", *msxfer.load_checkpoint().style_names)
    assert not list((work / "out").iterdir())


@pytest.mark.parametrize("args", [["walk.bvh", "-o", "out/x.bvh"],
                                  ["walk.bvh", "style.bvh", "--style", "old", "-o", "out/x.bvh"],
                                  ["walk.bvh", "style.bvh"]])
def test_usage_errors(work, args):
    r = _invoke("transfer", *args)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert not list((work / "out").iterdir())


def _truncated(work: Path) -> Path:
    data = (work / "walk.bvh").read_bytes()
    p = work / "truncated.bvh"
    p.write_bytes(data[: int(len(data) * 0.6)])
    return p


def _with_nan(work: Path) -> Path:
    lines = (work / "walk.bvh").read_text().splitlines(keepends=True)
    values = lines[-10].split()
    values[5] = "nan"
    lines[-10] = " ".join(values) + "\n"
    p = work / "nan.bvh"
    p.write_text("".join(lines))
    return p


def _not_bvh(work: Path) -> Path:
    p = work / "picture.bvh"
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    return p


def _text(work: Path) -> Path:
    p = work / "notes.bvh"
    p.write_text("shopping list: eggs, milk\n")
    return p


def _missing(work: Path) -> Path:
    return work / "missing.bvh"


BAD = {"missing": _missing, "truncated": _truncated, "nan": _with_nan, "not_bvh": _not_bvh, "text": _text}


@pytest.mark.parametrize("role", ["content", "style"])
@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_input_is_one_error_line_and_writes_nothing(work, kind, role):
    bad = BAD[kind](work)
    args = [bad, "style.bvh"] if role == "content" else ["walk.bvh", bad]
    r = _invoke("transfer", *args, "-o", "out/x.bvh")
    _one_error_line(r, bad.name)
    assert not list((work / "out").iterdir()), "no output and no temporary file"
    assert not [p for p in work.iterdir() if p.name.endswith(".tmp") or p.name.startswith(".")]


def test_debug_shows_the_real_exception(work):
    bad = _text(work)
    r = _invoke("--debug", "transfer", "walk.bvh", bad, "-o", "out/x.bvh")
    assert isinstance(r.exception, msxfer.BvhError)


def test_wrong_checkpoint_is_one_error_line(work):
    (work / "ck.pt").write_text("not a checkpoint")
    _one_error_line(_invoke("styles", "--checkpoint", "ck.pt"), "ck.pt")
    _one_error_line(_invoke("transfer", "walk.bvh", "style.bvh", "-o", "out/x.bvh", "--checkpoint", "ck.pt"),
                    "ck.pt")


def test_wrong_skeleton_is_one_error_line(work, wild_dir):
    shutil.copy(wild_dir / "ganimator_crab_dance.bvh", work / "crab.bvh")
    r = _invoke("transfer", "crab.bvh", "style.bvh", "-o", "out/x.bvh")
    _one_error_line(r, "crab.bvh", "not a humanoid skeleton", "no joint found for the head", "--joint-map")
    assert not list((work / "out").iterdir())


def test_preprocess_and_train_commands(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    synthetic.write_dataset(tmp_path / "bvh", frames=64)
    r = _invoke("preprocess", "bvh", "-o", "tiny.npz", "--json")
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["files"] == 12 and summary["styles"] == sorted(synthetic.STYLES) and summary["channels"] == 36
    before = (tmp_path / "tiny.npz").read_bytes()
    _one_error_line(_invoke("preprocess", "bvh", "-o", "tiny.npz"), "tiny.npz", "--force")
    assert (tmp_path / "tiny.npz").read_bytes() == before
    r = _invoke("train", "tiny.npz", "-o", "run", "--steps", "2", "--flow-steps", "2", "--width", "16",
                "--batch", "4", "--device", "cpu", "--separation", "silhouette", "--silhouette-target", "0.7", "--json")
    assert r.exit_code == 0, r.output
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["train"]["weights"]
    assert saved["separation"] == "silhouette" and saved["silhouette_target"] == 0.7
    result = json.loads(r.stdout)
    assert result["steps"] == 2 and Path(result["checkpoint"]).is_file()
    assert set(result["loss"]) >= {"content", "style", "triplet", "recon", "quat", "total"}
    _one_error_line(_invoke("train", "tiny.npz", "-o", "run", "--steps", "2", "--device", "cpu"), "--resume")
    styles = _invoke("styles", "--checkpoint", "run/model.pt")
    assert styles.exit_code == 0 and styles.stdout.splitlines() == sorted(synthetic.STYLES)


def test_unseen_style_checkpoint_has_no_bank_entry_for_its_held_out_style(tmp_path, xia_dir):
    ckpt = Path(__file__).resolve().parents[1] / "checkpoints" / "xia-unseen-strutting.pt"
    res = CliRunner().invoke(main, ["styles", "--checkpoint", str(ckpt), "--json"])
    info = json.loads(res.stdout)
    assert info["holdout_styles"] == ["strutting"] and "strutting" not in info["styles"]
    assert len(info["styles"]) == 7
    bad = CliRunner().invoke(main, ["transfer", str(xia_dir / "neutral_18_000.bvh"), "--style", "strutting",
                                    "-o", str(tmp_path / "o.bvh"), "--checkpoint", str(ckpt)])
    assert bad.exit_code != 0 and "unknown style 'strutting'" in bad.output and "old" in bad.output
    ok = CliRunner().invoke(main, ["transfer", str(xia_dir / "neutral_18_000.bvh"),
                                   str(xia_dir / "strutting_18_000.bvh"), "-o", str(tmp_path / "o.bvh"),
                                   "--checkpoint", str(ckpt)])
    assert ok.exit_code == 0, ok.output
    assert read_bvh(tmp_path / "o.bvh").n_frames == read_bvh(xia_dir / "neutral_18_000.bvh").n_frames
