"""Folders of contents: relative paths, failures, shards, reports, safe writes, scan rules, workers."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from msxfer import batch, read_bvh
from msxfer.cli import main

# short test-split clips (80-90 frames at 120 fps) keep every run quick
CONTENTS = {"angry_18_000.bvh": "a", "childlike_18_000.bvh": "b/c", "neutral_18_000.bvh": "", "sexy_18_000.bvh": "b"}
STYLE = "old_22_000.bvh"
REPORT_KEYS = {"input", "output", "frames", "seconds", "status", "error", "warning"}


@pytest.fixture
def work(tmp_path, xia_dir, monkeypatch) -> Path:
    """tmp_path/in/{a,b,b/c}/*.bvh (copies of Xia clips) and tmp_path/style.bvh; cwd = tmp_path."""
    for name, sub in CONTENTS.items():
        (tmp_path / "in" / sub).mkdir(parents=True, exist_ok=True)
        shutil.copy(xia_dir / name, tmp_path / "in" / sub / name)
    shutil.copy(xia_dir / STYLE, tmp_path / "style.bvh")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _run(*args):
    return CliRunner().invoke(main, ["transfer", *map(str, args)])


def _report(result) -> dict:
    return json.loads(result.stdout)


def _tree(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def _relative_inputs():
    return sorted(f"{sub}/{name}".lstrip("/") for name, sub in CONTENTS.items())


def test_folder_keeps_relative_paths(work):
    r = _run("in", "style.bvh", "-o", "out")
    assert r.exit_code == 0, r.output
    assert _tree(work / "out") == _relative_inputs()
    for rel in _relative_inputs():
        assert read_bvh(work / "out" / rel).n_frames == read_bvh(work / "in" / rel).n_frames
    assert "4 done, 0 failed, 0 skipped" in r.stdout


def test_one_bad_file_does_not_stop_the_rest(work):
    (work / "in" / "b" / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    r = _run("in", "style.bvh", "-o", "out")
    assert r.exit_code == 1
    assert _tree(work / "out") == _relative_inputs()
    assert "4 done, 1 failed" in r.stdout
    assert "broken.bvh" in r.stdout
    assert "Traceback" not in r.output and isinstance(r.exception, SystemExit)
    rep = _report(_run("in", "style.bvh", "-o", "out2", "--json"))
    failed = [f for f in rep["files"] if f["status"] == "failed"]
    assert len(failed) == 1 and failed[0]["input"].endswith("broken.bvh") and "broken.bvh" in failed[0]["error"]
    assert rep["done"] == 4 and rep["failed"] == 1


def test_failure_is_named_with_long_absolute_paths(work):
    deep = work / "a_rather_long_folder_name_for_mocap_takes" / "shoot_2024_11_03" / "performer_01"
    shutil.copytree(work / "in", deep)
    bad = deep / "b" / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    r = _run(deep, work / "style.bvh", "-o", work / "out")
    assert r.exit_code == 1
    assert any(str(bad) in line for line in r.output.splitlines()), r.output


def test_shards_partition_the_folder(work):
    one = _report(_run("in", "style.bvh", "-o", "out", "--shard", "1/2", "--json"))
    two = _report(_run("in", "style.bvh", "-o", "out", "--shard", "2/2", "--json"))
    a, b = {f["input"] for f in one["files"]}, {f["input"] for f in two["files"]}
    assert a and b and not a & b
    assert len(a | b) == len(CONTENTS)
    assert _tree(work / "out") == _relative_inputs()
    assert one["skipped"] == two["skipped"] == 0


@pytest.mark.parametrize("spec", ["0/2", "3/2", "x", "1/0"])
def test_bad_shard_is_one_error_line(work, spec):
    r = _run("in", "style.bvh", "-o", "out", "--shard", spec)
    assert r.exit_code != 0 and isinstance(r.exception, SystemExit)
    assert "--shard" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (work / "out").exists()


def test_json_report(work):
    r = _run("in", "style.bvh", "-o", "out", "--json")
    assert r.exit_code == 0
    rep = _report(r)
    assert rep["done"] == 4 and rep["failed"] == 0 and rep["skipped"] == 0
    assert len(rep["files"]) == 4
    for f in rep["files"]:
        assert set(f) >= REPORT_KEYS
        assert f["status"] == "done" and f["error"] == ""
        assert f["frames"] == read_bvh(f["input"]).n_frames
        assert f["seconds"] >= 0 and Path(f["output"]).is_file()
        assert Path(f["output"]).relative_to("out") == Path(f["input"]).relative_to("in")


def test_existing_output_is_kept_without_force_and_replaced_with_it(work):
    keep = work / "out" / "a" / "angry_18_000.bvh"
    keep.parent.mkdir(parents=True)
    keep.write_text("mine, do not touch\n")
    rep = _report(_run("in", "style.bvh", "-o", "out", "--json"))
    assert keep.read_text() == "mine, do not touch\n"
    skipped = [f for f in rep["files"] if f["status"] == "skipped"]
    assert [Path(f["output"]).name for f in skipped] == ["angry_18_000.bvh"] and "--force" in skipped[0]["error"]
    assert rep["done"] == 3
    r = _run("in", "style.bvh", "-o", "out", "--force", "--json")
    assert r.exit_code == 0 and _report(r)["done"] == 4
    assert read_bvh(keep).n_frames == read_bvh(work / "in" / "a" / "angry_18_000.bvh").n_frames


def test_existing_single_output_is_kept_without_force(work):
    out = work / "mine.bvh"
    out.write_text("mine\n")
    r = _run("in/neutral_18_000.bvh", "style.bvh", "-o", out)
    assert r.exit_code != 0 and "--force" in r.stderr
    assert out.read_text() == "mine\n"
    r = _run("in/neutral_18_000.bvh", "style.bvh", "-o", out, "--force")
    assert r.exit_code == 0 and read_bvh(out).n_frames == 79


@pytest.mark.parametrize("target", ["in/neutral_18_000.bvh", "style.bvh"])
def test_output_equal_to_an_input_is_refused(work, target):
    before = (work / target).read_bytes()
    r = _run("in/neutral_18_000.bvh", "style.bvh", "-o", target, "--force")
    assert r.exit_code != 0
    assert "overwrite an input" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert (work / target).read_bytes() == before


def test_output_linked_to_an_input_is_refused(work):
    (work / "out").mkdir()
    (work / "out" / "neutral_18_000.bvh").symlink_to(work / "in" / "neutral_18_000.bvh")
    before = (work / "in" / "neutral_18_000.bvh").read_bytes()
    r = _run("in", "style.bvh", "-o", "out", "--force", "--json")
    assert r.exit_code == 1
    assert (work / "in" / "neutral_18_000.bvh").read_bytes() == before


def test_output_folder_inside_the_input_folder_is_not_rescanned(work):
    first = _report(_run("in", "style.bvh", "-o", "in/styled", "--json"))
    assert first["done"] == 4
    second = _run("in", "style.bvh", "-o", "in/styled", "--force", "--json")
    assert second.exit_code == 0
    rep = _report(second)
    assert sorted(Path(f["input"]).relative_to("in").as_posix() for f in rep["files"]) == _relative_inputs()
    assert not (work / "in" / "styled" / "styled").exists()
    assert _tree(work / "in" / "styled") == _relative_inputs()


def test_symlinks_out_of_the_input_folder_are_not_followed(work, xia_dir):
    outside = work / "elsewhere"
    outside.mkdir()
    shutil.copy(xia_dir / "old_18_000.bvh", outside / "old_18_000.bvh")
    (work / "in" / "link.bvh").symlink_to(outside / "old_18_000.bvh")
    (work / "in" / "linked_dir").symlink_to(outside, target_is_directory=True)
    (work / "in" / "alias.bvh").symlink_to(work / "in" / "a" / "angry_18_000.bvh")  # stays inside: fine
    rep = _report(_run("in", "style.bvh", "-o", "out", "--json"))
    names = sorted(Path(f["input"]).relative_to("in").as_posix() for f in rep["files"])
    assert names == sorted(_relative_inputs() + ["alias.bvh"])
    assert not (work / "out" / "link.bvh").exists() and not (work / "out" / "linked_dir").exists()


def test_scan_folder_rules(tmp_path):
    (tmp_path / "a" / "skip").mkdir(parents=True)
    for rel in ("x.bvh", "a/Y.BVH", "a/skip/z.bvh", "a/notes.txt"):
        (tmp_path / rel).write_text("")
    found = batch.scan_folder(tmp_path, exclude=tmp_path / "a" / "skip")
    assert [p.relative_to(tmp_path).as_posix() for p in found] == ["a/Y.BVH", "x.bvh"]


def test_shard_is_deterministic_and_complete():
    items = list(range(11))
    parts = [batch.shard(items, f"{i}/3") for i in (1, 2, 3)]
    assert sorted(sum(parts, [])) == items
    assert parts == [batch.shard(items, f"{i}/3") for i in (1, 2, 3)]


def test_two_workers_write_the_same_files_as_one(work, monkeypatch):
    r1 = _run("in", "style.bvh", "-o", "one", "--jobs", "1")
    monkeypatch.setattr(batch, "GROUP_FILES", 1)  # four groups
    here = []
    original = batch.read_bvh

    def slow_here(path):  # this process dawdles, so that the worker (unpatched) takes groups too
        if str(path).startswith("in"):
            here.append(path)
        import time
        time.sleep(4)
        return original(path)

    monkeypatch.setattr(batch, "read_bvh", slow_here)
    r2 = _run("in", "style.bvh", "-o", "two", "--jobs", "2")
    assert len(here) < 4, "the worker process styled none of the files"
    assert r1.exit_code == 0 and r2.exit_code == 0, r2.output
    assert _tree(work / "one") == _tree(work / "two") == _relative_inputs()
    for rel in _relative_inputs():
        assert (work / "one" / rel).read_bytes() == (work / "two" / rel).read_bytes(), rel


def test_no_temporary_files_are_left(work):
    (work / "in" / "broken.bvh").write_text("HIERARCHY\n")
    _run("in", "style.bvh", "-o", "out")
    leftovers = [p for p in work.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".")]
    assert not leftovers


def test_unusual_input_is_styled_with_that_joint_held(work, xia_dir):
    """A joint turned about an axis the training data never uses: held at its training values
    inside the model, so it keeps the content's own motion and the rest is styled."""
    import numpy as np

    from msxfer import rotations as rot
    from msxfer import write_bvh

    m = read_bvh(xia_dir / "neutral_18_000.bvh")
    j = m.skeleton.index("RightHand")
    t = np.arange(m.n_frames)
    twist = rot.euler_to_quat(np.stack([0 * t, 0 * t, np.radians(15.0) * np.sin(t / 10)], -1), "ZYX")
    m.rotations[:, j] = rot.multiply(m.rotations[:, j], twist)
    write_bvh(work / "odd.bvh", m)
    res = _run("odd.bvh", "style.bvh", "-o", "odd_out.bvh", "--json")
    assert res.exit_code == 0, res.output
    row = _report(res)["files"][0]
    assert row["status"] == "done" and row["warning"] == ""
    out = read_bvh(work / "odd_out.bvh")
    held = np.abs(np.sum(out.rotations[:, j] * m.rotations[:, j], axis=-1))
    assert held.min() > 1 - 1e-9  # the hand's own local rotation, as written
    assert np.abs(out.rotations - m.rotations).max() > 1e-3  # and the rest is styled


def test_a_file_styled_alone_is_the_same_bytes_as_in_a_folder(work, monkeypatch):
    """Batching never changes a result: alone, in a group of 4 or in groups of 3 (other batch mates)."""
    assert _run("in", "style.bvh", "-o", "four").exit_code == 0
    monkeypatch.setattr(batch, "GROUP_FILES", 3)
    assert _run("in", "style.bvh", "-o", "three").exit_code == 0
    for rel in _relative_inputs():
        assert _run(f"in/{rel}", "style.bvh", "-o", "alone.bvh", "--force").exit_code == 0
        alone = (work / "alone.bvh").read_bytes()
        assert (work / "four" / rel).read_bytes() == alone == (work / "three" / rel).read_bytes(), rel


def test_groups_are_bounded_and_depend_only_on_the_jobs(tmp_path, monkeypatch):
    files = []
    for k, size in enumerate([10, 10, 50, 10, 10, 10, 10]):
        files.append(tmp_path / f"{k}.bvh")
        files[-1].write_bytes(b"x" * size)
    jobs = [batch.Job(str(f), str(f) + ".out") for f in files]
    monkeypatch.setattr(batch, "GROUP_FILES", 3)
    monkeypatch.setattr(batch, "GROUP_BYTES", 60)
    parts = batch.groups(jobs)
    assert [len(g) for g in parts] == [2, 2, 3]  # 10+10 (50 more is over 60), 50+10, then 3 files at most
    assert sum(parts, []) == jobs and batch.groups(jobs) == parts
    monkeypatch.setattr(batch, "TAIL_FILES", 1)  # several processes: the last 2 x 2 groups cut finer
    assert [len(g) for g in batch.groups(jobs, workers=2)] == [1, 1, 1, 1, 1, 1, 1]
    assert [len(g) for g in batch.groups(jobs * 3, workers=2)][:3] == [2, 2, 3] and sum(batch.groups(jobs * 3, 2), []) == jobs * 3


def test_warnings_stay_with_their_own_file_in_a_folder(work, xia_dir):
    import numpy as np

    from msxfer import rotations as rot
    from msxfer import write_bvh

    m = read_bvh(xia_dir / "neutral_18_000.bvh")
    j = m.skeleton.index("RightHand")
    t = np.arange(m.n_frames)
    twist = rot.euler_to_quat(np.stack([0 * t, 0 * t, np.radians(15.0) * np.sin(t / 10)], -1), "ZYX")
    m.rotations[:, j] = rot.multiply(m.rotations[:, j], twist)
    write_bvh(work / "in" / "odd.bvh", m)
    (work / "in" / "broken.bvh").write_text("HIERARCHY\n")
    res = _run("in", "style.bvh", "-o", "out", "--json")
    rows = {Path(r["input"]).name: r for r in _report(res)["files"]}
    assert rows["odd.bvh"]["status"] == "done"
    assert rows["broken.bvh"]["status"] == "failed" and "broken.bvh" in rows["broken.bvh"]["error"]
    others = [r for name, r in rows.items() if name not in ("odd.bvh", "broken.bvh")]
    assert len(others) == 4 and all(r["status"] == "done" and not r["warning"] for r in others)


def test_workers_start_before_this_process_loads_anything(work, monkeypatch):
    """``--jobs 2`` on a folder starts its worker before loading the checkpoint and the style, so
    that both processes import torch at once; the worker is closed on success and on failure."""
    from msxfer import cli

    events = []

    class Recorded(batch.Workers):
        def __init__(self, n, checkpoint=None):
            events.append(("start", n))
            super().__init__(n, checkpoint)

        def close(self):
            events.append(("close", self.n))
            super().close()

    loading = cli._load
    monkeypatch.setattr(batch, "Workers", Recorded)
    monkeypatch.setattr(cli, "_load", lambda c: events.append(("load", None)) or loading(c))
    monkeypatch.setattr(batch, "GROUP_FILES", 2)  # two groups: one worker beside this process
    assert _run("in", "style.bvh", "-o", "out", "--jobs", "2").exit_code == 0
    assert events == [("start", 1), ("load", None), ("close", 1)]
    assert _tree(work / "out") == _relative_inputs()
    events.clear()
    bad = _run("in", "--style", "no-such-style", "-o", "out2", "--jobs", "2")
    assert bad.exit_code != 0 and "no-such-style" in bad.output and "Traceback" not in bad.output
    assert events == [("start", 1), ("load", None), ("close", 1)]
    assert not (work / "out2").exists()


def test_a_worker_loads_the_checkpoint_its_task_names(monkeypatch):
    """A worker's task carries its setup: a checkpoint other than the one it loaded at start is
    loaded, and the same one is not loaded again."""
    from msxfer import checkpoint

    loads = []
    real = checkpoint.load_checkpoint
    monkeypatch.setattr(checkpoint, "load_checkpoint", lambda p=None: loads.append(p) or real(p))
    monkeypatch.setattr(batch, "_WORKER", {})
    batch._warm(None)
    ck = batch._WORKER["ck"]
    batch._configure((ck.path, "stats", 1.0, True, None))
    assert batch._WORKER["ck"] is ck and batch._WORKER["style"] == "stats" and loads == [None]
    other = checkpoint.shipped_dir() / "xia-unseen-strutting.pt"
    batch._configure((str(other), "s2", 0.5, False, None))
    assert batch._WORKER["ck"].path == str(other) and loads == [None, str(other)]
    assert (batch._WORKER["strength"], batch._WORKER["foot_lock"]) == (0.5, False)


def test_the_thread_count_does_not_change_a_byte(work, monkeypatch):
    """Batches compute with one thread whatever the caller's count (and leave it as they found it);
    a caller of ``msxfer.transfer`` may use any count: the bytes are the same, so the API, the
    command line and any ``--jobs`` agree."""
    import torch

    from msxfer import write_bvh
    from msxfer.checkpoint import load_checkpoint
    from msxfer.pipeline import transfer

    ck = load_checkpoint(None)
    stats = batch.resolve_style(batch.StyleRequest("old"), ck)
    files = sorted((work / "in").rglob("*.bvh"))
    before = torch.get_num_threads()
    used = []
    run_group = batch._run_group
    monkeypatch.setattr(batch, "_run_group", lambda *a: used.append(torch.get_num_threads()) or run_group(*a))
    try:
        torch.set_num_threads(3)
        jobs = [batch.Job(str(f), str(work / "batch" / f.name)) for f in files]
        assert [r.status for r in batch.run_jobs(jobs, ck, stats, 1.0, 1, progress=False)] == ["done"] * len(jobs)
        assert set(used) == {1} and torch.get_num_threads() == 3
        for n in (1, 3):
            torch.set_num_threads(n)
            (work / f"api{n}").mkdir()
            for f in files:
                write_bvh(work / f"api{n}" / f.name, transfer(read_bvh(f), stats, ck, 1.0, f.name))
    finally:
        torch.set_num_threads(before)
    for f in files:
        assert (work / "batch" / f.name).read_bytes() == (work / "api1" / f.name).read_bytes() \
            == (work / "api3" / f.name).read_bytes(), f.name


def test_a_file_whose_foot_lock_fails_fails_alone(work, monkeypatch):
    """The group's feet are locked in one pass; an error there fails only its own file, and the
    others are written as they would be alone."""
    from msxfer.footlock import solve

    r = _run("in", "--style", "old", "-o", "alone", "--json")
    assert r.exit_code == 0, r.output
    real = solve.lock_pass
    sexy = read_bvh(work / "in" / "b" / "sexy_18_000.bvh").n_frames

    def failing(output, *a):
        clips = a[-1]
        lengths = [output.n_frames] if clips is None else clips.lengths.tolist()
        if sexy in lengths:
            raise ValueError("this take's foot lock fails")
        return real(output, *a)

    monkeypatch.setattr(solve, "lock_pass", failing)
    r = _run("in", "--style", "old", "-o", "out", "--json")
    assert r.exit_code == 1
    rows = {Path(f["input"]).name: f for f in _report(r)["files"]}
    assert rows["sexy_18_000.bvh"]["status"] == "failed" and "foot lock fails" in rows["sexy_18_000.bvh"]["error"]
    assert sum(f["status"] == "done" for f in rows.values()) == 3
    assert sorted(_tree(work / "out")) == sorted(p for p in _tree(work / "alone") if not p.endswith("sexy_18_000.bvh"))
    for p in _tree(work / "out"):
        assert (work / "out" / p).read_bytes() == (work / "alone" / p).read_bytes()


def test_each_files_seconds_are_its_own(work, monkeypatch):
    """A file's seconds in the report are its own share of its group's work: summed over the group
    they are the time the group took, not a multiple of it (each file's used to run from its own
    finishing to its writing, across the rest of the group's)."""
    import time

    monkeypatch.setattr(batch, "GROUP_FILES", 4)  # one group of all four
    took = []
    run_group = batch._run_group

    def timed(*a):
        t0 = time.perf_counter()
        out = run_group(*a)
        took.append(time.perf_counter() - t0)
        return out

    monkeypatch.setattr(batch, "_run_group", timed)
    r = _run("in", "--style", "old", "-o", "out", "--json")
    assert r.exit_code == 0, r.output
    seconds = [f["seconds"] for f in _report(r)["files"]]
    assert len(took) == 1 and all(s > 0 for s in seconds)
    assert 0.9 * took[0] - 0.01 <= sum(seconds) <= took[0] + 0.01, (seconds, took)
