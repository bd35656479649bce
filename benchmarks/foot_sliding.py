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

from common import manifest_files, parser, single_thread


def measure(data: Path) -> tuple[int, int, float, float]:
    """Transfers scored, transfers refused as implausible, and the mean foot speeds during contacts
    of the contents and of the outputs."""
    from msxfer.bvh import read_bvh
    from msxfer.checkpoint import load_checkpoint
    from msxfer.evaluation import metrics as M
    from msxfer.motion import skeleton_height, world_positions

    warnings.simplefilter("ignore")
    single_thread()
    P = importlib.import_module("msxfer.pipeline" if importlib.util.find_spec("msxfer.pipeline") else "msxfer.transfer")
    ck = load_checkpoint(None)
    content_speed, output_speed, refused = [], [], 0
    for path in manifest_files(data, "test"):
        c = read_bvh(path)
        try:
            P.prepare(c, ck, path.name)
        except Exception:  # too short for the model: not styled
            continue
        pc, feet, scale = world_positions(c), M.foot_joints(c.skeleton.names), skeleton_height(c.skeleton)
        for style in sorted(ck.style_bank):
            try:
                out = P.transfer(c, P.style_from_bank(style, ck), ck, 1.0, path.name)
            except P.TransferError:  # refused as implausible: nothing is written, so nothing slides
                refused += 1
                continue
            a, b, _ = M.foot_sliding(pc, world_positions(out), feet, c.fps, scale)
            content_speed.append(a)
            output_speed.append(b)
    return len(output_speed), refused, float(np.nanmean(content_speed)), float(np.nanmean(output_speed))


def main() -> None:
    ap = parser(__doc__, data=True)
    ap.add_argument("--compare", type=Path, default=None, help="another source tree to score the same way")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # this tree only, one line
    args = ap.parse_args()
    n, refused, c, o = measure(args.data.resolve())
    print(f"{'this' if not args.one else 'compare':>7}: {n} transfers ({refused} refused), foot speed during contacts: content {c:.3f}, "
          f"output {o:.3f} ({100 * (o / c - 1):+.1f}%)", flush=True)
    if args.compare and not args.one:
        src = args.compare.resolve()
        subprocess.run([sys.executable, __file__, "--one", "--data", str(args.data.resolve())], check=True,
                       cwd=src, env={"PYTHONPATH": str(src), "PATH": ""})


if __name__ == "__main__":
    main()
