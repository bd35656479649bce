"""Packaging: the shipped checkpoints travel inside a regular install and are found the same way as
from an editable one; MSXFER_CHECKPOINT and shipped names; a missing checkpoint says where msxfer looked.

The wheel test builds a wheel of this tree, installs it (no dependencies) into a fresh virtualenv
that borrows this environment's third-party packages, and styles the example from a temporary folder."""
from __future__ import annotations

import configparser
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from msxfer.bvh import read_bvh
from msxfer.checkpoint import (DEFAULT_CHECKPOINT, ENV_VAR, CheckpointError, load_checkpoint, resolve_checkpoint,
                               shipped_checkpoints, shipped_dir)

ROOT = Path(__file__).resolve().parents[1]


def test_setup_cfg_lists_every_package():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    listed = set(cfg["options"]["packages"].split())
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "msxfer").rglob("__init__.py")}
    assert found | {"msxfer.shipped"} == listed, "setup.cfg [options] packages must name every package"


def test_shipped_checkpoints_are_the_repositorys_own():
    assert shipped_dir().resolve() == (ROOT / "checkpoints").resolve()  # this test runs from the source tree
    assert {"xia", "xia-any-rig", "xia-unseen-strutting"} <= set(shipped_checkpoints())
    assert DEFAULT_CHECKPOINT == shipped_checkpoints()["xia-any-rig"]


def test_a_shipped_name_a_path_and_the_environment_variable(monkeypatch, tmp_path):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert resolve_checkpoint() == DEFAULT_CHECKPOINT
    assert resolve_checkpoint("xia-unseen-strutting") == shipped_checkpoints()["xia-unseen-strutting"]
    assert resolve_checkpoint("xia-unseen-strutting.pt") == shipped_checkpoints()["xia-unseen-strutting"]
    copy = tmp_path / "mine.pt"
    shutil.copyfile(DEFAULT_CHECKPOINT, copy)
    assert resolve_checkpoint(copy) == copy
    monkeypatch.setenv(ENV_VAR, str(copy))
    assert load_checkpoint().path == str(copy)
    assert resolve_checkpoint("xia-any-rig") == DEFAULT_CHECKPOINT  # an explicit choice beats the variable


def test_missing_checkpoints_say_where_msxfer_looked(monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "gone.pt"))
    with pytest.raises(CheckpointError, match=f"gone.pt: checkpoint not found \\(set by {ENV_VAR}"):
        load_checkpoint()
    with pytest.raises(CheckpointError, match=r"no-such: checkpoint not found; looked .*\(shipped: .*xia"):
        load_checkpoint("no-such")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "xia")  # a path with folders is never taken for a shipped name


def _build_wheel(out: Path) -> Path:
    try:  # a setuptools that builds wheels on its own (70.1+) is used as it is; else pip isolates the build
        import setuptools
        modern = tuple(int(v) for v in setuptools.__version__.split(".")[:2]) >= (70, 1)
    except (ImportError, ValueError):
        modern = False
    isolation = ["--no-build-isolation"] if modern else []
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", *isolation, "-w", str(out), str(ROOT)],
                   check=True, capture_output=True, text=True)
    wheels = list(out.glob("msxfer-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_a_wheel_installed_in_a_fresh_virtualenv_styles_the_example(tmp_path):
    wheel = _build_wheel(tmp_path / "dist")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    py = bindir / ("python.exe" if os.name == "nt" else "python")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, text=True)
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # borrow torch, numpy, click, ... from this environment, after the venv's own msxfer
    borrowed = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(site) / "borrowed.pth").write_text("\n".join(sorted(borrowed)) + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()
    shutil.copyfile(ROOT / "examples" / "walk.bvh", work / "walk.bvh")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", ENV_VAR)}
    where = subprocess.run([str(py), "-c", "import msxfer, msxfer.checkpoint as c; print(msxfer.__file__); "
                            "print(c.DEFAULT_CHECKPOINT)"], cwd=work, env=env, check=True, capture_output=True,
                           text=True).stdout.split()
    assert all(Path(p).resolve().is_relative_to(venv.resolve()) for p in where), where  # not the source tree
    exe = str(bindir / "msxfer")
    run = subprocess.run([exe, "transfer", "walk.bvh", "--style", "old", "-o", "old.bvh"], cwd=work, env=env,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    out, content = read_bvh(work / "old.bvh"), read_bvh(work / "walk.bvh")
    assert out.n_frames == content.n_frames and out.skeleton.names == content.skeleton.names
    styles = subprocess.run([exe, "styles", "--checkpoint", "xia-unseen-strutting"], cwd=work, env=env,
                            capture_output=True, text=True)
    assert styles.returncode == 0 and "old" in styles.stdout, styles.stderr
    assert sorted(p.name for p in work.iterdir()) == ["old.bvh", "walk.bvh"]


def test_importing_the_package_does_not_import_torch_and_keeps_the_function():
    """``import msxfer`` (and the command line's own modules) leave torch for first use, so that
    ``msxfer transfer --jobs N`` starts its workers first; ``msxfer.transfer`` stays the function
    whatever is imported before it."""
    code = ("import sys, msxfer, msxfer.cli, msxfer.batch, msxfer.rig; assert 'torch' not in sys.modules, 'torch'; "
            "import msxfer.pipeline; assert callable(msxfer.transfer) and msxfer.transfer is msxfer.pipeline.transfer; "
            "assert set(msxfer.__all__) <= set(dir(msxfer)); [getattr(msxfer, n) for n in msxfer.__all__]; "
            "assert msxfer.rig.find_roles and not hasattr(msxfer, 'no_such_name')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
