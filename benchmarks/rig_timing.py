"""What the mapping adds to a transfer's time: the same Xia walk on its own skeleton and re-expressed
on a Mixamo-named, A-pose, centimetre skeleton (``msxfer.rig.reexpress``), runs interleaved, one
torch thread, median of each; and the mapping's own parts.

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
from msxfer.rig import checkpoint_rig
from msxfer.rig.reexpress import reexpress
from msxfer.pipeline import style_from_bank, transfer

WALK = Path(__file__).resolve().parents[2] / "shared" / "data" / "xia" / "neutral_01_000.bvh"


def _median(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def measure(repeat: int = 15) -> list[dict]:
    ck = load_checkpoint(None)
    style = style_from_bank("old", ck)
    walk = read_bvh(WALK)
    rows = []
    for tiles in (1, 10):
        native = walk.copy(rotations=np.concatenate([walk.rotations] * tiles),
                           translations=np.concatenate([walk.translations] * tiles))
        mapped = reexpress(native, names="mixamo", axes="apose", scale=7.0)
        pairs = []
        for _ in range(repeat):  # interleaved, so that a busy machine slows both alike
            pairs.append((_median(lambda: transfer(native, style, ck), 1), _median(lambda: transfer(mapped, style, ck), 1)))
        t_n, t_m = np.median([p[0] for p in pairs]), np.median([p[1] for p in pairs])
        rig = checkpoint_rig(mapped, ck)
        on_ck = rig.onto(mapped)
        rows.append(dict(frames=native.n_frames, native_s=t_n, mapped_s=t_m, added=(t_m - t_n) / t_n,
                         fit_ms=1e3 * _median(lambda: checkpoint_rig(mapped, ck), repeat),
                         onto_ms=1e3 * _median(lambda: rig.onto(mapped), repeat),
                         back_ms=1e3 * _median(lambda: rig.back(mapped, on_ck, on_ck), repeat),
                         native_check_ms=1e3 * _median(lambda: checkpoint_rig(native, ck), repeat)))
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    n = int(sys.argv[sys.argv.index("--repeat") + 1]) if "--repeat" in sys.argv else 15
    for r in measure(n):
        print(f"{r['frames']} frames at 120 fps: native {r['native_s']:.3f} s, mapped {r['mapped_s']:.3f} s "
              f"({100 * r['added']:+.1f}%); fit {r['fit_ms']:.1f} ms, onto {r['onto_ms']:.1f} ms, "
              f"back {r['back_ms']:.1f} ms; the native file's own check {r['native_check_ms']:.1f} ms")
