"""Transfer benchmark: CLI start-up, model cost against clip length, folder throughput.

    python benchmarks/transfer.py [--checkpoint CKPT] [--skip-long]

Prints, in one run: (1) end-to-end CLI wall time for one 10 s 120 fps clip next to a bare
``python -c "import torch"`` (target: at most 1.5x); (2) model milliseconds per 1000 content frames
for 10 s, 1 min and 10 min takes at 120 fps, with the peak memory of each and the share of the time
warm timings with and without the foot lock (best of two each, alternating; target: the 10-minute
take costs at most 11x the 1-minute one, under 2 GB); (3) folder throughput in content frames/s for
the 56 Xia test clips with --jobs 1 and --jobs 2. Long takes are made by concatenating Xia clips in
memory and written to a temporary folder, never into the project.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
XIA = ROOT.parent / "shared" / "data" / "xia"


def xia_test_files() -> list[Path]:
    rows = [r.split("\t") for r in (XIA / "MANIFEST.tsv").read_text().splitlines()]
    fi, si = rows[0].index("file"), rows[0].index("aberman_split")
    return [XIA / r[fi] for r in rows[1:] if r[si] == "test"]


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


def timed(cmd: list[str], repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t0)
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
for lock in (False, True, False):  # alternate: the attention mask of this length is now cached
    t0 = time.perf_counter()
    msxfer.transfer(m, style, ck, foot_lock=lock)
    best[lock] = min(best[lock], time.perf_counter() - t0)
dt, free = first, best[False]
print(json.dumps(dict(frames=m.n_frames, seconds=dt, seconds_lock=best[True], seconds_no_lock=free, peak_mb=peak)))
"""


def model_cost(path: Path, ckpt: str) -> dict:
    out = subprocess.run([sys.executable, "-c", MODEL_COST, str(path), ckpt], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default="")
    ap.add_argument("--skip-long", action="store_true", help="Leave out the 10-minute take.")
    args = ap.parse_args()
    ck_args = ["--checkpoint", args.checkpoint] if args.checkpoint else []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ten = long_take(10, tmp / "take_10s.bvh")
        base = timed([sys.executable, "-c", "import torch"])
        cli = timed([sys.executable, "-m", "msxfer", "transfer", str(ten), "--style", "old", "-o",
                     str(tmp / "o.bvh"), "--force"] + ck_args)
        print("(1) CLI start-up, one 10 s 120 fps clip (best of 3)")
        print(f"    python -c 'import torch': {base:.2f} s   msxfer transfer: {cli:.2f} s   ratio {cli / base:.2f}x (target <= 1.5x)")
        print("(2) model cost (transfer() only, 1 thread)")
        lengths = [("10 s", 10), ("1 min", 60)] + ([] if args.skip_long else [("10 min", 600)])
        costs = {}
        for label, sec in lengths:
            f = ten if sec == 10 else long_take(sec, tmp / f"take_{sec}.bvh")
            r = model_cost(f, args.checkpoint)
            costs[sec] = r
            print(f"    {label:>6}: {r['frames']:>6} frames  {r['seconds']:7.2f} s  "
                  f"{1000 * r['seconds'] / r['frames'] * 1000:8.1f} ms/1000 frames  peak {r['peak_mb']:.0f} MB  "
                  f"(warm: {r['seconds_lock']:.2f} s, {r['seconds_no_lock']:.2f} s without the foot lock)")
        if 600 in costs:
            print(f"    10 min / 1 min cost ratio: {costs[600]['seconds'] / costs[60]['seconds']:.2f}x (target <= 11x)")
        files = xia_test_files()
        inp = tmp / "xia_test"
        inp.mkdir()
        for f in files:
            shutil.copyfile(f, inp / f.name)  # copies in a temporary folder (links out of it are not followed)
        frames = sum(int(l.split()[1]) for f in files for l in f.read_text().splitlines()[:400] if l.startswith("Frames:"))
        print(f"(3) folder throughput, {len(files)} Xia test clips, {frames} frames")
        for jobs in (1, 2):
            t = timed([sys.executable, "-m", "msxfer", "transfer", str(inp), "--style", "old", "-o",
                       str(tmp / f"out{jobs}"), "--force", "--jobs", str(jobs)] + ck_args, repeat=1)
            print(f"    --jobs {jobs}: {t:6.2f} s  {frames / t:8.0f} content frames/s")


if __name__ == "__main__":
    main()
