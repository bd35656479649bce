"""What the mapping adds to a transfer's time: the same Xia walk on its own skeleton and re-expressed
on a Mixamo-named, A-pose, centimetre skeleton (``msxfer.rig.reexpress``), runs interleaved, one
torch thread, median of each; and the mapping's own parts.

The parts are timed as a transfer runs them, each on a rig fitted afresh: the fit, ``onto``, then
``back`` (which reads the forward kinematics ``onto`` left for the clip). The skeleton's side of the
fit is computed once per skeleton (a folder of one rig's takes shares it); "first file" is a
transfer with those caches cleared, as the first file of a new skeleton meets them.

    python benchmarks/rig_timing.py [--repeat N]
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

from msxfer.bvh import read_bvh
from msxfer.checkpoint import load_checkpoint
from msxfer.rig import checkpoint_rig, retarget
from msxfer.rig.reexpress import reexpress
from msxfer.pipeline import style_from_bank, transfer

WALK = Path(__file__).resolve().parents[2] / "shared" / "data" / "xia" / "neutral_01_000.bvh"


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _median(fn, repeat: int) -> float:
    return float(np.median([_seconds(fn) for _ in range(repeat)]))


def _forget_skeletons() -> None:
    """Clear the per-skeleton caches of the fit, as for the first file of a skeleton."""
    for cached in (retarget._standing_rest, retarget._rest_roles, retarget._checkpoint_side):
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
        mapped = reexpress(native, names="mixamo", axes="apose", scale=7.0)

        def first_file():
            _forget_skeletons()
            transfer(mapped, style, ck)

        runs = []
        for _ in range(repeat):  # interleaved, so that a busy machine slows all alike
            runs.append((_seconds(lambda: transfer(native, style, ck)), _seconds(lambda: transfer(mapped, style, ck)),
                         _seconds(first_file)))
        t_n, t_m, t_first = np.median(runs, axis=0)
        parts = np.median([_parts(mapped, ck) for _ in range(repeat)], axis=0)
        rows.append(dict(frames=native.n_frames, native_s=t_n, mapped_s=t_m, added=(t_m - t_n) / t_n,
                         first_s=t_first, first_added=(t_first - t_n) / t_n,
                         fit_ms=1e3 * parts[0], onto_ms=1e3 * parts[1], back_ms=1e3 * parts[2],
                         native_check_ms=1e3 * _median(lambda: checkpoint_rig(native, ck), repeat)))
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    n = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 15
    for r in measure(n):
        print(f"{r['frames']} frames at 120 fps: native {r['native_s']:.3f} s, mapped {r['mapped_s']:.3f} s "
              f"({100 * r['added']:+.1f}%; first file of its skeleton {r['first_s']:.3f} s, "
              f"{100 * r['first_added']:+.1f}%); fit {r['fit_ms']:.1f} ms, onto {r['onto_ms']:.1f} ms, "
              f"back {r['back_ms']:.1f} ms; the native file's own check {r['native_check_ms']:.1f} ms")
