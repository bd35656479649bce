"""Fixtures of the Blender tests: the ``bpy`` module (``pip install bpy==5.0.1``, Python 3.11), the
msxfer executable they run (``MSXFER_EXECUTABLE``, else ``msxfer`` on the PATH), and the add-on
installed from the zip ``msxfer blender-addon`` writes, as Blender's "Install from Disk" does.

Where bpy or the executable is absent the Blender tests skip, saying so, except in CI's Blender
step, where they fail (``blender_needs``).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from blender_needs import missing, require_bpy


@pytest.fixture(scope="package")
def bpy(tmp_path_factory):
    """The bpy module, with Blender's user folders (preferences, extensions) in a temporary folder."""
    require_bpy()
    os.environ["BLENDER_USER_RESOURCES"] = str(tmp_path_factory.mktemp("blender-user"))  # read when bpy loads
    import bpy

    return bpy


@pytest.fixture(scope="package")
def msxfer_exe() -> str:
    """The msxfer program the add-on runs (from msxfer's own virtualenv: the bpy one has no torch)."""
    exe = os.environ.get("MSXFER_EXECUTABLE") or shutil.which("msxfer")
    if not exe or shutil.which(exe) is None:
        missing(f"no msxfer executable (MSXFER_EXECUTABLE={os.environ.get('MSXFER_EXECUTABLE', '')!r}, PATH)")
    return shutil.which(exe)


@pytest.fixture(scope="package")
def addon_zip(msxfer_exe, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("addon") / "msxfer_blender.zip"
    r = subprocess.run([msxfer_exe, "blender-addon", "-o", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return path


@pytest.fixture(scope="package")
def addon(bpy, addon_zip) -> str:
    """The add-on installed from the zip as an extension (Blender 4.2+'s Install from Disk) and
    enabled; its module name."""
    r = bpy.ops.extensions.package_install_files(filepath=str(addon_zip), repo="user_default",
                                                 enable_on_install=True)
    assert r == {"FINISHED"}
    name = "bl_ext.user_default.msxfer_blender"
    assert name in bpy.context.preferences.addons
    return name


@pytest.fixture
def scene(bpy, addon, msxfer_exe, monkeypatch):
    """An empty scene, the add-on enabled, and msxfer found through ``MSXFER_EXECUTABLE``."""
    monkeypatch.setenv("MSXFER_EXECUTABLE", msxfer_exe)
    bpy.ops.wm.read_homefile(use_empty=True)
    if addon not in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_enable(module=addon)
    return bpy.context.scene
