"""The add-on outside Blender: its Blender-free half (``msxfer.blender.runner``), the zip that
``msxfer blender-addon`` writes, and what the zip may import. These run in msxfer's own virtualenv;
``test_in_blender.py`` runs the add-on in Blender."""
from __future__ import annotations

import ast
import configparser
import json
import os
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner

import msxfer
from msxfer.blender import runner
from msxfer.blender.package import FILES, FOLDER
from msxfer.cli import main

ROOT = Path(__file__).resolve().parents[2]
# what the add-on's modules may import: Blender's own modules and the standard library
BLENDER_MODULES = {"bpy", "bpy_extras", "mathutils"}


def _script(path: Path, body: str) -> Path:
    """An executable Python script standing in for msxfer."""
    path.write_text(f"#!{sys.executable}\nimport sys, time\n{body}\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_the_executable_comes_from_the_preference_then_the_variable_then_the_path(tmp_path):
    pref, var, on_path = (_script(tmp_path / name, "") for name in ("pref", "var", "msxfer"))
    env = {runner.ENV_VAR: str(var), "PATH": str(tmp_path)}
    assert runner.find_executable(str(pref), env) == str(pref)
    assert runner.find_executable("", env) == str(var)
    assert runner.find_executable("  ", {"PATH": str(tmp_path)}) == str(on_path)


def test_a_missing_executable_says_where_it_was_looked_for(tmp_path):
    with pytest.raises(runner.AddonError, match=r"not found: .*gone \(set by the add-on preference\)"):
        runner.find_executable(str(tmp_path / "gone"), {runner.ENV_VAR: sys.executable})
    with pytest.raises(runner.AddonError, match=r"not found: .*gone \(set by MSXFER_EXECUTABLE\)"):
        runner.find_executable("", {runner.ENV_VAR: str(tmp_path / "gone")})
    with pytest.raises(runner.AddonError, match="add-on preferences or MSXFER_EXECUTABLE, or put msxfer on the PATH"):
        runner.find_executable("", {"PATH": str(tmp_path)})


def test_command_lines(tmp_path):
    clip = tmp_path / "Proud_01.BVH"
    clip.write_text("")
    assert runner.transfer_command("msxfer", "in.bvh", "out.bvh", " old ") == [
        "msxfer", "transfer", "in.bvh", "--style", "old", "-o", "out.bvh", "--strength", "1.0", "--foot-lock"]
    cmd = runner.transfer_command("msxfer", "in.bvh", "out.bvh", str(clip), 0.25, False, "xia-unseen-strutting")
    assert cmd == ["msxfer", "transfer", "in.bvh", str(clip), "-o", "out.bvh", "--strength", "0.25",
                   "--no-foot-lock", "--checkpoint", "xia-unseen-strutting"]
    assert runner.styles_command("m") == ["m", "styles", "--json"]
    assert runner.styles_command("m", "c.pt") == ["m", "styles", "--json", "--checkpoint", "c.pt"]
    with pytest.raises(runner.AddonError, match="choose a style"):
        runner.transfer_command("msxfer", "in.bvh", "out.bvh", "")
    with pytest.raises(runner.AddonError, match="gone.bvh: style clip not found"):
        runner.transfer_command("msxfer", "in.bvh", "out.bvh", str(tmp_path / "gone.bvh"))
    with pytest.raises(runner.AddonError, match="strength nan"):
        runner.transfer_command("msxfer", "in.bvh", "out.bvh", "old", float("nan"))


def test_bone_names_that_cannot_go_through_bvh():
    runner.check_bone_names(["Hips", "mixamorig:LeftArm", "Bone.001"])
    with pytest.raises(runner.AddonError, match=r"spaces cannot go through BVH: 'Left Arm', 'a\\tb'; rename"):
        runner.check_bone_names(["Hips", "Left Arm", "a\tb"])


def test_action_names():
    assert runner.action_name("walk", "old") == "walk.old"
    assert runner.action_name("walk|take", "/clips/Proud_01.BVH") == "walk|take.Proud_01"


def test_the_styles_come_from_msxfer_styles_json():
    r = CliRunner().invoke(main, ["styles", "--json"])
    assert r.exit_code == 0, r.output
    names = runner.parse_styles(r.stdout)
    assert "old" in names and names == json.loads(r.stdout)["styles"]
    for bad in ("", "[]", '{"styles": [1]}', "Error: x"):
        with pytest.raises(runner.AddonError, match="unexpected output"):
            runner.parse_styles(bad)


def test_one_report_line_from_what_msxfer_printed():
    err = "Warning: odd\nError: /tmp/x/content.bvh: not a humanoid skeleton\n"
    assert runner.error_line(err, 1) == "msxfer: /tmp/x/content.bvh: not a humanoid skeleton"
    assert runner.error_line(err, 1, {"/tmp/x/content.bvh": 'action "walk"'}) == \
        'msxfer: action "walk": not a humanoid skeleton'
    assert runner.error_line("Traceback (most recent call last):\n  ...\nKeyError: 'x'\n", 1) == "msxfer: KeyError: 'x'"
    assert runner.error_line("", -9) == "msxfer exited with status -9"
    assert runner.warning_lines(err) == ["odd"]


def test_msxfer_gets_no_python_variables_of_blender():
    env = runner.child_environment({"PYTHONHOME": "/blender/python", "PYTHONPATH": "x", "PATH": "/bin", "HOME": "/h"})
    assert env == {"PATH": "/bin", "HOME": "/h"}


def test_run_reports_progress_output_and_errors(tmp_path):
    ticks = []
    ok = runner.run([str(_script(tmp_path / "ok", "time.sleep(0.35); print('done')"))], tick=ticks.append, poll_s=0.05)
    assert ok.stdout == "done\n" and ticks and ticks == sorted(ticks)
    bad = _script(tmp_path / "bad", "print('Error: no good', file=sys.stderr); sys.exit(1)")
    with pytest.raises(runner.AddonError, match="^msxfer: no good$"):
        runner.run([str(bad)])
    with pytest.raises(runner.AddonError, match="cannot run msxfer"):
        runner.run([str(tmp_path / "absent")])


def _write_zip(tmp_path, *extra):
    out = tmp_path / "msxfer_blender.zip"
    return out, CliRunner().invoke(main, ["blender-addon", "-o", str(out), *extra])


def test_the_add_on_zip_holds_bl_info_and_the_manifest(tmp_path):
    out, r = _write_zip(tmp_path)
    assert r.exit_code == 0, r.output
    assert r.stdout.strip() == f"{out}: Blender add-on msxfer_blender {msxfer.__version__} ({len(FILES)} files)"
    with zipfile.ZipFile(out) as zf:
        assert sorted(zf.namelist()) == sorted(f"{FOLDER}/{f}" for f in FILES)
        init = zf.read(f"{FOLDER}/__init__.py").decode()
        manifest = zf.read(f"{FOLDER}/blender_manifest.toml").decode()
    (info,) = [ast.literal_eval(n.value) for n in ast.parse(init).body
               if isinstance(n, ast.Assign) and n.targets[0].id == "bl_info"]
    assert info["version"] == tuple(int(v) for v in msxfer.__version__.split("."))
    assert info["blender"] >= (4, 2, 0) and info["category"] == "Animation"
    tomllib = pytest.importorskip("tomllib")
    m = tomllib.loads(manifest)
    assert (m["schema_version"], m["id"], m["type"], m["blender_version_min"]) == ("1.0.0", "msxfer_blender", "add-on",
                                                                                   "4.2.0")
    assert m["version"] == msxfer.__version__ and len(m["tagline"]) <= 64 and not m["tagline"].endswith(".")


def test_the_add_on_imports_neither_torch_nor_msxfer(tmp_path):
    """Each zipped module imports only the standard library, Blender's modules and its own (relative);
    the Blender-free half not even Blender's."""
    out, r = _write_zip(tmp_path)
    assert r.exit_code == 0, r.output
    with zipfile.ZipFile(out) as zf:
        sources = {n: zf.read(n).decode() for n in zf.namelist() if n.endswith(".py")}
    for name, text in sources.items():
        tops = set()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.Import):
                tops |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                tops.add(node.module.split(".")[0])
        allowed = set(sys.stdlib_module_names) | ({"__future__"} if name.endswith("runner.py") else
                                                  BLENDER_MODULES | {"__future__"})
        assert tops <= allowed, (name, tops - allowed)
    code = "import sys, msxfer.blender, msxfer.blender.runner; assert not {'torch', 'bpy'} & set(sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


def test_the_zip_is_refused_over_an_existing_file_and_the_same_every_time(tmp_path):
    out, _ = _write_zip(tmp_path)
    first = out.read_bytes()
    _, r = _write_zip(tmp_path)
    assert r.exit_code == 1 and r.stderr.strip() == f"Error: {out}: already exists (use --force to overwrite)"
    assert out.read_bytes() == first
    _, r = _write_zip(tmp_path, "--force", "--json")
    assert r.exit_code == 0 and json.loads(r.stdout)["version"] == msxfer.__version__
    assert out.read_bytes() == first  # fixed times: the same sources give the same bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_a_bad_output_path_is_one_error_line(tmp_path):
    r = CliRunner().invoke(main, ["blender-addon", "-o", str(tmp_path / "no" / "such" / "a.zip")])
    assert r.exit_code == 1 and r.stderr.strip() == f"Error: {tmp_path / 'no' / 'such'}: no such folder"
    r = CliRunner().invoke(main, ["blender-addon", "-o", str(tmp_path)])
    assert r.exit_code == 2 and "is a directory" in r.stderr


def test_a_regular_install_carries_the_manifest():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert "*.toml" in cfg["options.package_data"]["msxfer.blender"].split()
    assert (ROOT / "msxfer" / "blender" / "blender_manifest.toml").is_file()
