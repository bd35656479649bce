"""msxfer.bvh against an independent reader: bvhio (float32, its own Euler and hierarchy code).

bvhio hangs on some malformed files, so it only ever sees well-formed shared files, and it runs in
a subprocess with a time bound per file and overall. To keep this fast, each file is cut to a
window of at most WINDOW consecutive frames (header and frame lines verbatim, ``Frames:`` set to
the window) in a temporary folder; both readers read that same file. Joint world positions are
compared on every frame of the window, joints in file (depth-first) order, within
``1e-3 * (largest offset) + 1e-3`` file units (bvhio computes in float32).
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from msxfer.bvh import read_bvh
from msxfer.motion import world_positions

pytest.importorskip("bvhio")

WINDOW = 40
XIA_SAMPLE = 40
BANDAI_SAMPLE = 20

# wild files bvhio cannot be the oracle for, each checked by hand against the file:
EXCLUDED = {
    # the malformed file (two OFFSET/CHANNELS pairs in ROOT): must fail, never given to bvhio
    "broken_head_double_offset.bvh": "malformed",
    # bvhio rejects the UTF-8 byte-order mark ('First line must be only "HIERARCHY"')
    "derived_bom_crlf.bvh": "bvhio rejects a BOM",
    # bvhio compares channel names case-sensitively and skips 'ZPosition' without consuming its
    # column, so every later channel of the frame is read one column early (ours reads it as
    # Zposition, identical to bvh_anim_simple.bvh it was derived from: see test_bvh.py)
    "derived_ZPosition_case.bvh": "bvhio shifts columns on a miscased channel name",
    # no frames to compare
    "derived_zero_frames.bvh": "0 frames",
}

_BVHIO_SCRIPT = textwrap.dedent(r"""
    import json, signal, sys
    import numpy as np
    import bvhio

    class Hang(Exception):
        pass

    def on_alarm(signum, frame):
        raise Hang("bvhio took longer than %s s" % per_file)

    paths, out, per_file = json.loads(sys.stdin.read())
    signal.signal(signal.SIGALRM, on_alarm)
    result, errors = {}, {}
    for key, path in paths.items():
        signal.alarm(per_file)
        try:
            root = bvhio.readAsHierarchy(path)
            n = root.getKeyframeRange()[1] + 1
            frames = []
            for f in range(n):
                root.loadPose(f, recursive=True)
                frames.append([tuple(j.PositionWorld) for j, _, _ in root.layout()])
            result[key] = np.array(frames, dtype=np.float64)
        except BaseException as e:  # report, never hang
            errors[key] = "%s: %s" % (type(e).__name__, e)
        finally:
            signal.alarm(0)
    np.savez(out, **result)
    print(json.dumps(errors))
""")


def _window(src, dst, size: int = WINDOW):
    """Copy of ``src`` with at most ``size`` consecutive frames from its middle (lines verbatim)."""
    raw = src.read_bytes()
    lines = raw.splitlines(keepends=True)
    k = next(i for i, line in enumerate(lines) if line.strip().startswith(b"Frames:"))
    assert lines[k + 1].strip().startswith(b"Frame Time")
    declared = int(lines[k].split(b":")[1])
    frames = [line for line in lines[k + 2:] if line.strip()][:declared]
    start = max(0, (len(frames) - size) // 2)
    chosen = frames[start:start + size]
    ending = re.search(rb"(\r\n|\n|\r)$", lines[k])
    eol = ending.group(1) if ending else b"\n"
    frames_line = re.sub(rb"\d+", str(len(chosen)).encode(), lines[k], count=1)
    if not chosen[-1].endswith((b"\n", b"\r")):
        chosen[-1] = chosen[-1] + eol
    dst.write_bytes(b"".join(lines[:k]) + frames_line + lines[k + 1] + b"".join(chosen))
    return dst


@pytest.fixture(scope="module")
def oracle(shared_data, tmp_path_factory):
    """Window copies of the chosen files and bvhio's world positions for each of them."""
    folder = tmp_path_factory.mktemp("oracle")
    chosen = {}
    for f in sorted((shared_data / "wild").glob("*.bvh")):
        if f.name not in EXCLUDED:
            chosen[f"wild/{f.name}"] = f
    xia = sorted((shared_data / "xia").glob("*.bvh"))
    for f in xia[::max(1, len(xia) // XIA_SAMPLE)][:XIA_SAMPLE]:
        chosen[f"xia/{f.name}"] = f
    bandai = sorted((shared_data / "bandai-namco-1").glob("*.bvh"))
    for f in bandai[::max(1, len(bandai) // BANDAI_SAMPLE)][:BANDAI_SAMPLE]:
        chosen[f"bandai/{f.name}"] = f
    windows = {key: str(_window(f, folder / key.replace("/", "__"))) for key, f in chosen.items()}
    out = folder / "bvhio.npz"
    proc = subprocess.run([sys.executable, "-c", _BVHIO_SCRIPT],
                          input=json.dumps([windows, str(out), 30]), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    errors = json.loads(proc.stdout.strip().splitlines()[-1])
    with np.load(out) as data:
        theirs = {k: data[k] for k in data.files}
    return windows, theirs, errors


def _compare(oracle, prefix: str, expected_count: int) -> None:
    windows, theirs, errors = oracle
    keys = [k for k in windows if k.startswith(prefix)]
    assert len(keys) == expected_count
    problems = []
    for key in keys:
        if key in errors:
            problems.append(f"{key}: bvhio failed: {errors[key]}")
            continue
        m = read_bvh(windows[key])
        ours = world_positions(m)
        ref = theirs[key]
        if ours.shape != ref.shape:
            problems.append(f"{key}: shape {ours.shape} vs bvhio {ref.shape}")
            continue
        tol = 1e-3 * np.linalg.norm(m.skeleton.offsets, axis=-1).max() + 1e-3
        err = np.abs(ours - ref).max()
        if not err <= tol:
            problems.append(f"{key}: world positions differ by {err:.3g} (tolerance {tol:.3g})")
    assert not problems, "\n".join(problems)


def test_wild_files_agree_with_bvhio(oracle):
    _compare(oracle, "wild/", 37 - len(EXCLUDED))


def test_xia_sample_agrees_with_bvhio(oracle):
    _compare(oracle, "xia/", XIA_SAMPLE)


def test_bandai_sample_agrees_with_bvhio(oracle):
    _compare(oracle, "bandai/", BANDAI_SAMPLE)


def test_window_copies_read_like_the_originals(oracle, shared_data):
    """The cut copies hold the originals' frames: ours reads the same rotations from both."""
    windows, _, _ = oracle
    for key in ("wild/pybvh_test2_yxz_crlf.bvh", "wild/cmu_12_01_walk.bvh", "wild/dme_rest.bvh"):
        full = read_bvh(shared_data / key)
        cut = read_bvh(windows[key])
        start = max(0, (full.n_frames - WINDOW) // 2)
        assert np.array_equal(cut.rotations, full.rotations[start:start + cut.n_frames])
        assert cut.source.header == full.source.header
