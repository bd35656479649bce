"""A library as a job array: shards with their own reports, reruns that skip what is done, one merged summary."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from msxfer.cli import main
from msxfer.reports import ReportError, merge

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "examples" / "job_array.sh"
CLIPS = ("angry_18_000.bvh", "childlike_18_000.bvh", "neutral_18_000.bvh", "sexy_18_000.bvh", "proud_18_000.bvh")


def _row(name, status, frames=10):
    return dict(input=name, output=name + ".out", status=status, frames=frames, seconds=0.1, error="", warning="")


def _write(path: Path, rows) -> Path:
    path.write_text(json.dumps(dict(files=rows)))
    return path


def test_merge_keeps_the_row_that_did_the_work(tmp_path):
    first = _write(tmp_path / "1.json", [_row("a", "done"), _row("b", "failed", 0), _row("c", "done")])
    again = _write(tmp_path / "2.json", [_row("a", "skipped", 0), _row("b", "done"), _row("d", "skipped", 0)])
    m = merge([first, again])
    status = {r["input"]: r["status"] for r in m["files"]}
    assert status == {"a": "done", "b": "done", "c": "done", "d": "skipped"}
    assert (m["done"], m["failed"], m["skipped"], m["frames"], m["reports"]) == (3, 0, 1, 30, 2)


def test_merge_refuses_what_is_not_a_report(tmp_path):
    (tmp_path / "x.json").write_text('{"files": [{"name": 1}]}')
    with pytest.raises(ReportError, match="x.json: not an msxfer transfer report"):
        merge([tmp_path / "x.json"])
    res = CliRunner().invoke(main, ["report", "merge", str(tmp_path / "missing.json")])
    assert res.exit_code == 1 and "missing.json" in res.output and "Traceback" not in res.output


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_job_array_example_styles_a_library_in_shards(tmp_path, xia_dir):
    lib = tmp_path / "takes"
    (lib / "day2").mkdir(parents=True)
    for k, name in enumerate(CLIPS):
        shutil.copy(xia_dir / name, lib / ("day2" if k % 2 else "") / name)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}", COUNT="2")
    out = tmp_path / "styled"

    def task(i: int, **extra) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", str(SCRIPT), str(lib), str(out), "old"], env=dict(env, TASK=str(i), **extra),
                              capture_output=True, text=True)

    assert all(task(i).returncode == 0 for i in (1, 2))
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.bvh"))
    assert written == sorted(p.relative_to(lib).as_posix() for p in lib.rglob("*.bvh"))
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.bvh")}
    rerun = task(2)  # a task run again: it skips what it wrote
    latest = max((out / ".reports").glob("shard-2-of-2-*.json"), key=lambda p: p.stat().st_mtime_ns)
    assert rerun.returncode == 0 and json.loads(latest.read_text())["skipped"] > 0
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.bvh")} == before
    slurm = task(1, SLURM_ARRAY_TASK_ID="0", SLURM_ARRAY_TASK_MIN="0", SLURM_ARRAY_TASK_COUNT="2")
    assert rerun.returncode == 0 and slurm.returncode == 0, slurm.stderr
    reports = sorted(str(p) for p in (out / ".reports").glob("*.json"))
    res = CliRunner().invoke(main, ["report", "merge", *reports, "-o", str(tmp_path / "summary.json")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["done"] == len(CLIPS) and summary["failed"] == 0 and summary["skipped"] == 0
    assert f"{len(CLIPS)} files from 4 reports: {len(CLIPS)} done" in res.output
