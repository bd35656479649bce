"""What the mapping adds to a transfer's time: the same Xia walk on its own skeleton and re-expressed
on a Mixamo-named, A-pose, centimetre skeleton (``msxfer.rig.reexpress``), runs interleaved, one
torch thread, median of each; and the mapping's own parts.

The parts are timed as a transfer runs them, each on a rig fitted afresh: the fit, ``onto``, then
``back`` (which reads the forward kinematics ``onto`` left for the clip). The skeleton's side of the
fit is computed once per skeleton (a folder of one rig's takes shares it); "first file" is a
transfer with those caches cleared, as the first file of a new skeleton meets them.

With ``--folder N`` it also styles a folder of the first N Xia clips, written as they are and
re-expressed, by the command line (``msxfer transfer DIR --style old --jobs 1 --json``, into a
temporary folder, never into the project), the two runs interleaved ``--folder-repeat`` times:
the files' own seconds summed (the report's ``seconds``: reading, mapping, preparing, finishing,
writing and each file's share of the group's passes), and the wall time.

    python benchmarks/rig_timing.py [--repeat N] [--folder N [--folder-repeat K]]
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import MIXAMO_CM, XIA, children_cpu, parser, seconds, single_thread
from msxfer.bvh import read_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.rig import checkpoint_rig, fit
from msxfer.rig.reexpress import reexpress
from msxfer.pipeline import style_from_bank, transfer

WALK = XIA / "neutral_01_000.bvh"


def _median(fn, repeat: int) -> float:
    return float(np.median([seconds(fn) for _ in range(repeat)]))


def _forget_skeletons() -> None:
    """Clear the per-skeleton caches of the fit, as for the first file of a skeleton."""
    for cached in (fit._standing_rest, fit._rest_roles, fit._checkpoint_side):
        cached.cache_clear()


def _parts(mapped, ck) -> tuple[float, float, float]:
    """Seconds of the fit, ``onto`` and ``back`` of one transfer's mapping, on a fresh rig."""
    t0 = time.perf_counter()
    rig = checkpoint_rig(mapped, ck)
    t1 = time.perf_counter()
    on_ck = rig.onto(mapped)
    t2 = time.perf_counter()
    rig.back(mapped, on_ck, on_ck)
    return t1 - t0, t2 - t1, time.perf_counter() - t2


def measure(repeat: int = 15) -> list[dict]:
    ck = load_checkpoint(None)
    style = style_from_bank("old", ck)
    walk = read_bvh(WALK)
    rows = []
    for tiles in (1, 10):
        native = walk.copy(rotations=np.concatenate([walk.rotations] * tiles),
                           translations=np.concatenate([walk.translations] * tiles))
        mapped = reexpress(native, **MIXAMO_CM)

        def first_file():
            _forget_skeletons()
            transfer(mapped, style, ck)

        runs = []
        for _ in range(repeat):  # interleaved, so that a busy machine slows all alike
            runs.append((seconds(lambda: transfer(native, style, ck)), seconds(lambda: transfer(mapped, style, ck)),
                         seconds(first_file)))
        t_n, t_m, t_first = np.median(runs, axis=0)
        parts = np.median([_parts(mapped, ck) for _ in range(repeat)], axis=0)
        rows.append(dict(frames=native.n_frames, native_s=t_n, mapped_s=t_m, added=(t_m - t_n) / t_n,
                         first_s=t_first, first_added=(t_first - t_n) / t_n,
                         fit_ms=1e3 * parts[0], onto_ms=1e3 * parts[1], back_ms=1e3 * parts[2],
                         native_check_ms=1e3 * _median(lambda: checkpoint_rig(native, ck), repeat)))
    return rows


def folder(n_files: int, repeat: int = 2) -> dict:
    """Seconds of the command line on a folder of ``n_files`` Xia clips as they are and re-expressed
    (medians of ``repeat`` interleaved runs): the files' own, summed, and the wall time."""
    from msxfer.bvh import write_bvh

    clips = sorted(WALK.parent.glob("*.bvh"))[:n_files]
    with tempfile.TemporaryDirectory() as tmp:
        dirs = {"native": Path(tmp) / "native", "mapped": Path(tmp) / "mapped"}
        for d in dirs.values():
            d.mkdir()
        for path in clips:
            m = read_bvh(path)
            write_bvh(dirs["native"] / path.name, m)
            write_bvh(dirs["mapped"] / path.name, reexpress(m, **MIXAMO_CM))
        runs, statuses = {k: [] for k in dirs}, {}
        for r in range(repeat):
            for kind, d in dirs.items():
                out = Path(tmp) / f"out-{kind}-{r}"
                t0, c0 = time.perf_counter(), children_cpu()
                done = subprocess.run([sys.executable, "-m", "msxfer", "transfer", str(d), "--style", "old", "-o",
                                       str(out), "--jobs", "1", "--json"], capture_output=True, text=True)
                wall, cpu = time.perf_counter() - t0, children_cpu() - c0
                files = json.loads(done.stdout)["files"]  # a file refused (implausible) is refused alike in both
                runs[kind].append((sum(f["seconds"] for f in files), wall, cpu))
                statuses[kind] = sorted((Path(f["input"]).name, f["status"]) for f in files)
    assert statuses["native"] == statuses["mapped"], "the two folders' files ended differently"
    out = dict(files=len(clips), refused=sum(st != "done" for _, st in statuses["native"]))
    for i, key in enumerate(("own", "wall", "cpu")):
        out[key] = {k: float(np.median([r[i] for r in v])) for k, v in runs.items()}
        out[f"{key}_added"] = out[key]["mapped"] / out[key]["native"] - 1
    return out


if __name__ == "__main__":
    ap = parser(__doc__)
    ap.add_argument("--repeat", type=int, default=15, help="runs of each transfer; the median")
    ap.add_argument("--folder", type=int, default=0, help="also style a folder of the first N Xia clips")
    ap.add_argument("--folder-repeat", type=int, default=2, help="interleaved runs of the folder; the median")
    args = ap.parse_args()
    single_thread()
    n = args.repeat
    if args.folder:
        f = folder(args.folder, args.folder_repeat)
        print(f"folder of {f['files']} Xia clips ({f['refused']} refused in both), --jobs 1: files' own seconds {f['own']['native']:.2f} s native, "
              f"{f['own']['mapped']:.2f} s re-expressed ({100 * f['own_added']:+.1f}%); wall "
              f"{f['wall']['native']:.2f} s, {f['wall']['mapped']:.2f} s ({100 * f['wall_added']:+.1f}%); CPU "
              f"{f['cpu']['native']:.2f} s, {f['cpu']['mapped']:.2f} s ({100 * f['cpu_added']:+.1f}%)")
    for r in measure(n):
        print(f"{r['frames']} frames at 120 fps: native {r['native_s']:.3f} s, mapped {r['mapped_s']:.3f} s "
              f"({100 * r['added']:+.1f}%; first file of its skeleton {r['first_s']:.3f} s, "
              f"{100 * r['first_added']:+.1f}%); fit {r['fit_ms']:.1f} ms, onto {r['onto_ms']:.1f} ms, "
              f"back {r['back_ms']:.1f} ms; the native file's own check {r['native_check_ms']:.1f} ms")
