"""BVH read/write speed: msxfer.bvh against bvhio, and a 10-minute 120 fps take.

    python benchmarks/bvh_io.py [--files N] [--rounds R] [--dir D] [--skip-bvhio] [--skip-long]

* Xia (all 572 files unless ``--files``): ours and bvhio read every file and write back what they
  read, in the same run. The machine may be shared, so the files are split into batches and the
  two libraries alternate batch by batch (load changes hit both alike); the best of ``--rounds``
  passes is kept for each. Reading includes opening the file; writing includes creating it.
  bvhio reads with ``bvhio.readAsBvh`` (its raw parser; ``readAsHierarchy`` adds a much slower
  conversion) and writes with ``bvhio.writeBvh`` on the container it read. Targets: our read
  >= 15x and our write >= 10x bvhio's frames per second. "no header cache" reads every file as if
  its skeleton were new (msxfer caches parsed hierarchies by their exact text; all Xia files share
  one). Files are written to /dev/shm (tmpfs) when there is one (``--dir`` to choose): on a disk
  mounted with ``discard``, replacing a file costs milliseconds of TRIM that would swamp both
  libraries' own times.
* Long take: 72,000 frames (10 minutes at 120 fps) made by concatenating Xia clips in memory and
  written to a temporary file; reading and writing it are timed in fresh subprocesses that report
  their peak memory: ``VmHWM`` of the whole process, which includes the interpreter and everything
  ``import msxfer`` loads (shown separately, "after imports"), and for writing also the motion
  being written (loaded from .npy); and the ``tracemalloc`` peak of a second run of the operation
  alone. The time is that of the first run in the fresh process (so it pays for first-touch page
  faults). Targets: < 2 s and < 500 MB each.

This is not a test; it prints a table. It needs ../shared/data/xia.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, XIA, parser, print_table
from msxfer import bvh
from msxfer.bvh import reader as bvh_reader
from msxfer.motion import Motion

LONG_FRAMES = 72_000


def _batches(items: list, size: int) -> list[list]:
    return [items[i:i + size] for i in range(0, len(items), size)]


def bench_xia(files: list[Path], rounds: int, with_bvhio: bool, where: str | None) -> dict:
    if with_bvhio:
        import bvhio
    tmp = Path(tempfile.mkdtemp(prefix="bvh_bench_", dir=where))
    batches = _batches(files, 16)
    best = {}
    frames = 0
    for _ in range(rounds):
        t = {"ours_read": 0.0, "ours_cold": 0.0, "ours_write": 0.0, "bvhio_read": 0.0,
             "bvhio_write": 0.0}
        frames = 0
        for batch in batches:
            start = time.perf_counter()
            for f in batch:  # every file as if its skeleton were new: header cache emptied
                bvh_reader._HEADER_CACHE.clear()
                bvh.read_bvh(f)
            t["ours_cold"] += time.perf_counter() - start
            start = time.perf_counter()
            motions = [bvh.read_bvh(f) for f in batch]
            t["ours_read"] += time.perf_counter() - start
            frames += sum(m.n_frames for m in motions)
            start = time.perf_counter()
            for k, m in enumerate(motions):
                bvh.write_bvh(tmp / f"ours_{k}.bvh", m)
            t["ours_write"] += time.perf_counter() - start
            if with_bvhio:
                start = time.perf_counter()
                containers = [bvhio.readAsBvh(str(f)) for f in batch]
                t["bvhio_read"] += time.perf_counter() - start
                start = time.perf_counter()
                for k, c in enumerate(containers):
                    bvhio.writeBvh(str(tmp / f"bvhio_{k}.bvh"), c)
                t["bvhio_write"] += time.perf_counter() - start
        for key, value in t.items():
            best[key] = min(best.get(key, float("inf")), value)
    for f in tmp.iterdir():
        f.unlink()
    tmp.rmdir()
    return {"frames": frames, "files": len(files), **best}


def make_long_take(files: list[Path], directory: Path) -> tuple[Path, int]:
    """Concatenate Xia clips (all one skeleton) to LONG_FRAMES frames; write the take as BVH, and
    its arrays as .npy (so that the write benchmark can start from a motion without reading BVH)."""
    rotations, translations, total = [], [], 0
    first = None
    for f in files:
        m = bvh.read_bvh(f)
        first = first or m
        if m.skeleton.names != first.skeleton.names:
            continue
        take = min(m.n_frames, LONG_FRAMES - total)
        rotations.append(m.rotations[:take])
        translations.append(m.translations[:take])
        total += take
        if total >= LONG_FRAMES:
            break
    while total < LONG_FRAMES:  # fewer files than needed (--files): repeat what there is
        take = min(len(rotations[0]), LONG_FRAMES - total)
        rotations.append(rotations[0][:take])
        translations.append(translations[0][:take])
        total += take
    long = Motion(first.skeleton, np.concatenate(rotations), np.concatenate(translations),
                  first.frame_time, first.source)
    path = directory / "long_take.bvh"
    bvh.write_bvh(path, long)
    np.save(directory / "rotations.npy", long.rotations)
    np.save(directory / "translations.npy", long.translations)
    (directory / "clip.txt").write_text(str(files[0]))
    return path, long.n_frames


_CHILD = r"""
import gc, json, resource, sys, time, tracemalloc
from pathlib import Path
import numpy as np
sys.path.insert(0, {root!r})
from msxfer import bvh
from msxfer.motion import Motion
path, mode = Path({path!r}), {mode!r}

def peak_rss():
    # VmHWM of this process image; ru_maxrss would include the parent's size at fork time
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

def build():
    clip = bvh.read_bvh(path.with_name("clip.txt").read_text())
    return Motion(clip.skeleton, np.load(path.with_name("rotations.npy")),
                  np.load(path.with_name("translations.npy")), clip.frame_time, clip.source)

def run(motion):
    start = time.perf_counter()
    if mode == "read":
        motion = bvh.read_bvh(path)
    else:
        bvh.write_bvh(path.with_name("out.bvh"), motion)
    return time.perf_counter() - start, motion

base = peak_rss()                                # the interpreter with numpy and msxfer imported
motion = build() if mode == "write" else None   # setup, not measured
seconds, result = run(motion)                    # first run: peak RSS of this process
rss = peak_rss()
frames = result.n_frames
del result
gc.collect()
tracemalloc.start()                              # second run: what the operation allocates
traced, result = run(motion)
_, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
del result
print(json.dumps(dict(seconds=seconds, traced_seconds=traced, traced_peak=peak, rss=rss,
                      base=base, frames=frames)))
"""


def bench_long(path: Path, mode: str) -> dict:
    code = _CHILD.format(root=str(ROOT), path=str(path), mode=mode)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    if out.returncode:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--files", type=int, default=0, help="use only the first N Xia files (0: all)")
    ap.add_argument("--rounds", type=int, default=2, help="passes over the files; the best is kept")
    ap.add_argument("--skip-bvhio", action="store_true")
    ap.add_argument("--skip-long", action="store_true")
    ap.add_argument("--dir", default=None,
                    help="where to write (default: /dev/shm when it exists, else the temp folder)")
    args = ap.parse_args()
    where = args.dir or ("/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK)
                         else None)
    files = sorted(XIA.glob("*.bvh"))
    if not files:
        sys.exit(f"no Xia files in {XIA}")
    if args.files:
        files = files[:args.files]

    r = bench_xia(files, args.rounds, not args.skip_bvhio, where)
    n = r["frames"]
    rows = [("library / operation", "seconds", "frames/s", "vs bvhio", "target")]
    for op, target in (("read", 15), ("write", 10)):
        ours = n / r[f"ours_{op}"]
        if args.skip_bvhio:
            rows.append((f"msxfer {op}", f"{r[f'ours_{op}']:.2f}", f"{ours:,.0f}", "-", f">= {target}x"))
            continue
        theirs = n / r[f"bvhio_{op}"]
        rows.append((f"msxfer {op}", f"{r[f'ours_{op}']:.2f}", f"{ours:,.0f}", f"{ours / theirs:.1f}x",
                     f">= {target}x " + ("ok" if ours / theirs >= target else "MISSED")))
        rows.append((f"bvhio {op}", f"{r[f'bvhio_{op}']:.2f}", f"{theirs:,.0f}", "1.0x", ""))
        if op == "read":
            cold = n / r["ours_cold"]
            rows.insert(-1, ("msxfer read, no header cache", f"{r['ours_cold']:.2f}", f"{cold:,.0f}",
                             f"{cold / theirs:.1f}x", "(information)"))
    print(f"\n{r['files']} Xia files, {n:,} frames, best of {args.rounds} interleaved passes, "
          f"files written to {where or tempfile.gettempdir()}\n")
    print_table(rows)

    if not args.skip_long:
        with tempfile.TemporaryDirectory(prefix="bvh_long_", dir=where) as d:
            path, frames = make_long_take(files, Path(d))
            size = path.stat().st_size
            rows = [("long take", "seconds", "frames/s", "peak RSS", "after imports", "traced peak",
                     "target")]
            for mode in ("read", "write"):
                res = bench_long(path, mode)
                ok = res["seconds"] < 2 and res["rss"] < 500e6
                rows.append((f"{mode} {frames:,} frames ({size / 1e6:.0f} MB)", f"{res['seconds']:.2f}",
                             f"{frames / res['seconds']:,.0f}", f"{res['rss'] / 1e6:.0f} MB",
                             f"{res['base'] / 1e6:.0f} MB", f"{res['traced_peak'] / 1e6:.0f} MB",
                             "< 2 s, < 500 MB " + ("ok" if ok else "MISSED")))
            print()
            print_table(rows)


if __name__ == "__main__":
    main()
