"""What aligning exemplars costs per transfer, against the whole-clip rule, in one run.

    python benchmarks/exemplar_cost.py [--checkpoint CKPT] [--repeat 3]

Every Xia test file is styled in-process (``pipeline.transfer``, one torch thread, foot lock and
plausibility check on) with a named style and with a style clip, by the checkpoint as it is (its
exemplar bank) and by the same checkpoint without its bank (the whole-clip rule), the two
interleaved file by file so that a busy machine slows both alike. Prints the median seconds per
transfer of each, their ratio (target: at most 1.5), and the content frames per second of each.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np

from common import manifest_files, parser, single_thread


def main() -> None:
    ap = parser(__doc__, checkpoint=True)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    single_thread()
    warnings.simplefilter("ignore")
    from msxfer import pipeline as TR
    from msxfer.bvh import read_bvh
    from msxfer.checkpoint import load_checkpoint

    ck = load_checkpoint(args.checkpoint)
    if ck.exemplars is None:
        raise SystemExit(f"{ck.path}: no exemplar bank to measure")
    whole = replace(ck, exemplars=None)
    files = manifest_files(split="test")
    motions = [read_bvh(f) for f in files]
    clip = motions[len(motions) // 2]
    styles = {"named": (TR.style_from_bank("old", ck), TR.style_from_bank("old", whole)),
              "clip": (TR.style_from_motions([(clip, "clip")], ck), TR.style_from_motions([(clip, "clip")], whole))}
    frames = sum(m.n_frames for m in motions)
    for label, (st_bank, st_whole) in styles.items():
        t_bank, t_whole = [], []
        for _ in range(args.repeat):
            for m in motions:
                for which, model, st in (("bank", ck, st_bank), ("whole", whole, st_whole)):
                    t0 = time.perf_counter()
                    try:
                        TR.transfer(m, st, model, 1.0)
                    except TR.ImplausibleError:
                        pass  # refused: its cost counts all the same
                    (t_bank if which == "bank" else t_whole).append(time.perf_counter() - t0)
        b, w = np.array(t_bank).reshape(args.repeat, -1), np.array(t_whole).reshape(args.repeat, -1)
        per_b, per_w = np.median(b, 0), np.median(w, 0)  # per file, the median of the repeats
        print(f"{label:5s} style: {len(motions)} files, median {np.median(per_b) * 1e3:.1f} ms per transfer with the "
              f"bank against {np.median(per_w) * 1e3:.1f} ms without (ratio {np.median(per_b / per_w):.2f}); "
              f"{frames / per_b.sum():,.0f} against {frames / per_w.sum():,.0f} content frames/s in one process")


if __name__ == "__main__":
    main()
