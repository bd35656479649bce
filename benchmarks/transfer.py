"""Transfer benchmark: CLI start-up, cost and memory against clip length, folder throughput.

    python benchmarks/transfer.py [--checkpoint CKPT] [--skip-long] [--compare SRC_DIR] [--repeat N]
                                [--folder-repeat N]

Prints, in one run, each figure next to its baseline measured the same way:
(1) CLI start-up: one 10 s 120 fps clip through ``msxfer transfer``, next to a bare
    ``python -c "import torch"`` (target: the ratio no worse than before, 1.2-1.3x);
(2) cost against length: ``transfer()`` on 10 s, 1 min and 10 min takes at 120 fps, one thread,
    with the peak memory of the process (targets: the 10-minute take under 1 GB, its cost at most
    11x the 1-minute one);
(3) folder throughput on all 572 Xia files (79,829 frames) and on the 56 test files, with --jobs 1
    and 2, start-up included, in content frames/s (targets: 12,000 with 2 jobs, 8,000 with 1, and
    within 10% of linear scaling), next to the floor of reading and writing the same files with the
    project's own BVH I/O, and checks that --jobs 1 and 2 write the same bytes.
    Linear scaling start-up included is out of reach by construction: with start-up ``S`` (paid by
    every process, in parallel) and work ``W`` (one process), it is at most ``(S + W) / (2 S + W)``,
    84% for the 572 files' S = 1.9 s and W = 8.3 s measured on the project's machine (88% for a
    quicker start-up, S = 1.3 s with W = 8 s). So the scaling of the work after start-up is printed too:
    ``(T1 - S) / (2 (T2 - S))`` with ``S`` the bare ``import torch`` of (1), a lower bound of any
    process's start-up (so the figure errs low), and with ``S`` the time of the ``--jobs 1`` run
    outside its files' own seconds (``--json``): its start-up, the style, the table and the exit.
``--compare SRC_DIR`` runs (1) and (3) with another source tree too (``PYTHONPATH=SRC_DIR``, a
``git worktree`` of an earlier commit, say), interleaved with this one. Long takes are made by
concatenating Xia clips in memory and written to a temporary folder, never into the project.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import ROOT, XIA, children_cpu, manifest_files, parser


def long_take(seconds: float, out: Path) -> Path:
    """A take of ``seconds`` at 120 fps: Xia clips end to end, each moved to start where the last ended."""
    from msxfer.bvh import read_bvh, write_bvh

    clips = [read_bvh(f) for f in sorted(XIA.glob("neutral_*.bvh"))[:40]]
    need = int(seconds * 120)
    rots, trans, n, k = [], [], 0, 0
    while n < need:
        c = clips[k % len(clips)]
        t = c.translations.copy()
        if trans:
            t[:, 0, [0, 2]] += trans[-1][-1, 0, [0, 2]] - t[0, 0, [0, 2]]
        rots.append(c.rotations)
        trans.append(t)
        n += c.n_frames
        k += 1
    m = clips[0].copy(rotations=np.concatenate(rots)[:need], translations=np.concatenate(trans)[:need])
    write_bvh(out, m)
    return out


def env_for(src: Path | None) -> dict:
    env = dict(os.environ)
    env.pop("MSXFER_CHECKPOINT", None)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    return env


def timed(cmd: list[str], env: dict, repeat: int, ok=(0,), cpu: list | None = None,
          stdout: list | None = None) -> float:
    """Best wall time of ``repeat`` runs; exit statuses other than ``ok`` stop the benchmark. With
    ``cpu``, the CPU seconds (user + system) of each run, its worker processes included, are
    appended to it: a figure that time stolen by a busy host does not inflate. With ``stdout``, each
    run's output is appended to it."""
    best = float("inf")
    for _ in range(repeat):
        before = children_cpu()
        t0 = time.perf_counter()
        run = subprocess.run(cmd, capture_output=True, env=env, cwd=env.get("PYTHONPATH", ROOT))
        if run.returncode not in ok:
            raise SystemExit(f"{' '.join(cmd)} exited {run.returncode}: {run.stderr.decode()[-500:]}")
        best = min(best, time.perf_counter() - t0)
        if stdout is not None:
            stdout.append(run.stdout.decode())
        if cpu is not None:
            cpu.append(children_cpu() - before)
    return best


MODEL_COST = r"""
import json, resource, sys, time
import torch
import msxfer
torch.set_num_threads(1)
ck = msxfer.load_checkpoint(sys.argv[2] or None)
m = msxfer.read_bvh(sys.argv[1])
style = msxfer.style_from_bank(ck.style_names[0], ck)
t0 = time.perf_counter()
out = msxfer.transfer(m, style, ck)
first = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
best = {True: first, False: float("inf")}
for lock in (False, True, False):  # alternate; the attention masks are now cached
    t0 = time.perf_counter()
    msxfer.transfer(m, style, ck, foot_lock=lock)
    best[lock] = min(best[lock], time.perf_counter() - t0)
print(json.dumps(dict(frames=m.n_frames, seconds=first, seconds_lock=best[True], seconds_no_lock=best[False],
                      peak_mb=peak)))
"""

IO_FLOOR = r"""
import sys, time
from pathlib import Path
from msxfer.bvh import read_bvh, write_bvh
src, dst = Path(sys.argv[1]), Path(sys.argv[2])
for f in sorted(src.glob("*.bvh")):
    write_bvh(dst / f.name, read_bvh(f))
"""


def model_cost(path: Path, ckpt: str) -> dict:
    out = subprocess.run([sys.executable, "-c", MODEL_COST, str(path), ckpt], check=True, capture_output=True,
                         text=True, env=env_for(None))
    return json.loads(out.stdout.strip().splitlines()[-1])


def folder(files: list[Path], dest: Path) -> tuple[Path, int]:
    dest.mkdir()
    for f in files:
        shutil.copyfile(f, dest / f.name)  # copies in a temporary folder (links out of it are not followed)
    frames = sum(int(line.split()[1]) for f in files for line in f.read_text().splitlines()[:400]
                 if line.startswith("Frames:"))
    return dest, frames


def files_seconds(report: str) -> float:
    """The files' own seconds summed, from a ``--json`` report: the work of the run, less its start-up."""
    return float(sum(f["seconds"] for f in json.loads(report)["files"]))


def same_bytes(a: Path, b: Path) -> bool:
    fa, fb = sorted(a.rglob("*.bvh")), sorted(b.rglob("*.bvh"))
    return [p.name for p in fa] == [p.name for p in fb] and all(x.read_bytes() == y.read_bytes() for x, y in zip(fa, fb))


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--checkpoint", default="", help="default: the shipped checkpoint")
    ap.add_argument("--skip-long", action="store_true", help="Leave out the 10-minute take.")
    ap.add_argument("--compare", type=Path, default=None, help="Another source tree to time the same way.")
    ap.add_argument("--repeat", type=int, default=3, help="Best of N for the start-up timings.")
    ap.add_argument("--folder-repeat", type=int, default=1,
                    help="Rounds of the folder runs (each tree and --jobs value once per round); the median.")
    args = ap.parse_args()
    ck_args = ["--checkpoint", args.checkpoint] if args.checkpoint else []
    trees = [("this", None)] + ([("compare", args.compare.resolve())] if args.compare else [])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ten = long_take(10, tmp / "take_10s.bvh")
        print(f"(1) CLI start-up, one 10 s 120 fps clip (best of {args.repeat})")
        base = timed([sys.executable, "-c", "import torch"], env_for(None), args.repeat)
        print(f"    python -c 'import torch': {base:.2f} s")
        for label, src in trees:
            cli = timed([sys.executable, "-m", "msxfer", "transfer", str(ten), "--style", "old", "-o",
                         str(tmp / "o.bvh"), "--force"] + ck_args, env_for(src), args.repeat)
            print(f"    msxfer transfer ({label}): {cli:.2f} s   ratio {cli / base:.2f}x")
        print("(2) cost against length (transfer() only, 1 thread)")
        lengths = [("10 s", 10), ("1 min", 60)] + ([] if args.skip_long else [("10 min", 600)])
        costs = {}
        for label, sec in lengths:
            f = ten if sec == 10 else long_take(sec, tmp / f"take_{sec}.bvh")
            r = costs[sec] = model_cost(f, args.checkpoint)
            print(f"    {label:>6}: {r['frames']:>6} frames  {r['seconds']:7.2f} s  "
                  f"{1e6 * r['seconds'] / r['frames']:8.1f} ms/1000 frames  peak {r['peak_mb']:.0f} MB  "
                  f"(warm: {r['seconds_lock']:.2f} s, {r['seconds_no_lock']:.2f} s without the foot lock)")
        if 600 in costs:
            print(f"    10 min / 1 min cost: {costs[600]['seconds'] / costs[60]['seconds']:.2f}x (target <= 11x); "
                  f"peak {costs[600]['peak_mb']:.0f} MB (target <= 1024)")
        for name, files in (("all 572 Xia files", manifest_files()), ("the 56 Xia test files", manifest_files(XIA, "test"))):
            inp, frames = folder(files, tmp / f"in_{len(files)}")
            print(f"(3) folder throughput, {name}, {frames} frames (start-up included)")
            floor = tmp / f"io_{len(files)}"
            floor.mkdir()
            t_io = timed([sys.executable, "-c", IO_FLOOR, str(inp), str(floor)], env_for(None), 1)
            print(f"    read + write with msxfer.bvh only: {t_io:6.2f} s  {frames / t_io:8.0f} frames/s")
            times: dict = {}  # (label, jobs) -> seconds of each round
            cpus: dict = {}  # (label, jobs) -> CPU seconds of each round
            work: dict = {}  # label -> the files' own seconds summed (--json) in each --jobs 1 round
            for _ in range(args.folder_repeat):  # rounds interleave the trees, so a busy spell slows both
                for label, src in trees:
                    for jobs in (1, 2):
                        out = tmp / f"out_{label}_{len(files)}_{jobs}"
                        report: list = []
                        times.setdefault((label, jobs), []).append(timed(
                            [sys.executable, "-m", "msxfer", "transfer", str(inp), "--style", "old", "-o", str(out),
                             "--force", "--jobs", str(jobs), "--json"] + ck_args, env_for(src), 1,
                            ok=(0, 1),  # 1: three Xia clips are too short for the model, and say so
                            cpu=cpus.setdefault((label, jobs), []), stdout=report))
                        if jobs == 1:
                            work.setdefault(label, []).append(files_seconds(report[0]))
            for label, _ in trees:
                t = {jobs: float(np.median(times[label, jobs])) for jobs in (1, 2)}
                for jobs in (1, 2):
                    spread = times[label, jobs]
                    print(f"    {label:>7} --jobs {jobs}: {t[jobs]:6.2f} s  {frames / t[jobs]:8.0f} content frames/s"
                          + (f"  (median of {len(spread)}: {min(spread):.2f}-{max(spread):.2f} s)" if len(spread) > 1
                             else "") + f"; CPU {np.median(cpus[label, jobs]):.2f} s")
                same = same_bytes(tmp / f"out_{label}_{len(files)}_1", tmp / f"out_{label}_{len(files)}_2")
                after = (t[1] - base) / (2 * (t[2] - base))  # the work after each process's start-up
                start = t[1] - float(np.median(work[label]))  # --jobs 1's wall time less its files' own seconds
                measured = (f"{100 * (t[1] - start) / (2 * (t[2] - start)):.0f}% with S = {start:.2f} s, --jobs 1's "
                            "time outside its files" if start > 0 else  # a release whose files' seconds overlapped
                            "no measured S: this tree's per-file seconds overlap")
                print(f"    {label:>7} scaling 1 -> 2 jobs: {t[1] / t[2]:.2f}x ({100 * t[1] / (2 * t[2]):.0f}% of linear; "
                      f"after start-up {100 * after:.0f}% with S = import torch, {measured}); "
                      f"same bytes with 1 and 2 jobs: {same}")


if __name__ == "__main__":
    main()
