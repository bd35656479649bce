"""Foot sliding of transfers against their contents: every Xia test content styled with every style
of the checkpoint's bank at strength 1, foot lock on; the mean horizontal foot speed over the
content's contact frames (``evaluation.metrics.foot_sliding``), of the contents and of the outputs.

    python benchmarks/foot_sliding.py [--compare SRC_DIR] [--data ../shared/data/xia]

``--compare SRC_DIR`` scores another source tree (a ``git worktree`` of an earlier commit) the same
way, in a process of its own.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def measure(data: Path) -> tuple[int, float, float]:
    import torch

    from msxfer.bvh import read_bvh
    from msxfer.checkpoint import load_checkpoint
    from msxfer.evaluation import metrics as M
    from msxfer.motion import skeleton_height, world_positions

    warnings.simplefilter("ignore")
    torch.set_num_threads(1)
    P = importlib.import_module("msxfer.pipeline" if importlib.util.find_spec("msxfer.pipeline") else "msxfer.transfer")
    ck = load_checkpoint(None)
    rows = [line.split("\t") for line in (data / "MANIFEST.tsv").read_text().splitlines()]
    fi, si = rows[0].index("file"), rows[0].index("aberman_split")
    content_speed, output_speed = [], []
    for r in rows[1:]:
        if r[si] != "test":
            continue
        c = read_bvh(data / r[fi])
        try:
            P.prepare(c, ck, r[fi])
        except Exception:  # too short for the model: not styled
            continue
        pc, feet, scale = world_positions(c), M.foot_joints(c.skeleton.names), skeleton_height(c.skeleton)
        for style in sorted(ck.style_bank):
            out = P.transfer(c, P.style_from_bank(style, ck), ck, 1.0, r[fi])
            a, b, _ = M.foot_sliding(pc, world_positions(out), feet, c.fps, scale)
            content_speed.append(a)
            output_speed.append(b)
    return len(output_speed), float(np.nanmean(content_speed)), float(np.nanmean(output_speed))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", type=Path, default=None)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "xia")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # this tree only, one line
    args = ap.parse_args()
    n, c, o = measure(args.data.resolve())
    print(f"{'this' if not args.one else 'compare':>7}: {n} transfers, foot speed during contacts: content {c:.3f}, "
          f"output {o:.3f} ({100 * (o / c - 1):+.1f}%)", flush=True)
    if args.compare and not args.one:
        src = args.compare.resolve()
        subprocess.run([sys.executable, __file__, "--one", "--data", str(args.data.resolve())], check=True,
                       cwd=src, env={"PYTHONPATH": str(src), "PATH": ""})


if __name__ == "__main__":
    main()
