"""Where a folder transfer's time goes: CPU seconds per stage over the Xia folder, in one process.

    python benchmarks/stages.py [--style old] [--limit N]

Reads, prepares, styles (the flow, in the CLI's groups), finishes (and maps a mapped file back onto its own
skeleton), locks the feet and checks (each a group at once) and writes every file as
``msxfer transfer FOLDER --style old -o OUT --jobs 1`` does, timing each stage with
``time.process_time`` (CPU time, which time stolen by the host does not inflate); start-up (``import
torch``, the checkpoint) is not in it. Outputs go to a temporary folder that is removed. A file the gate
refuses is counted and not written (the CLI styles it again by the whole-clip rule).
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from common import XIA, parser, single_thread
from msxfer import pipeline as P
from msxfer.batch import Job, groups
from msxfer.bvh import read_bvh
from msxfer.bvh.writer import write_bvh
from msxfer.checkpoint import load_checkpoint


def measure(style_name: str = "old", limit: int | None = None) -> tuple[dict[str, float], int, int, int]:
    """CPU seconds per stage, files styled, content frames, files refused as implausible."""
    single_thread()
    ck = load_checkpoint(None)
    style = P.style_from_bank(style_name, ck)
    files = sorted(XIA.rglob("*.bvh"))[:limit]
    spent = dict(read=0.0, prepare=0.0, flow=0.0, change=0.0, apply=0.0, back=0.0, foot_lock=0.0, check=0.0,
                 write=0.0)

    def timed(stage, fn, *args, **kw):
        t = time.process_time()
        out = fn(*args, **kw)
        spent[stage] += time.process_time() - t
        return out

    done = frames = refused = 0
    with tempfile.TemporaryDirectory() as tmp:
        for group in groups([Job(str(f), str(Path(tmp) / f"{k}.bvh")) for k, f in enumerate(files)]):
            items = []
            for job in group:
                motion = timed("read", read_bvh, job.input)
                try:
                    items.append((job, timed("prepare", P.prepare, motion, ck, job.input)))
                except P.TransferError:
                    continue  # too short: the CLI reports it and goes on
            decoded = timed("flow", P.stylize, [p for _, p in items], style, ck, 1.0)
            outs = []
            for (job, item), dec in zip(items, decoded):
                delta = timed("change", P._change, item, dec, ck)
                out = timed("apply", P._finish_on_checkpoint, item, delta, ck)
                if item.rig is not None:  # a mapped file (every file, with a checkpoint that reads positions)
                    out = timed("back", item.rig.back, item.original, item.content, out)
                outs.append(out)
            # the foot lock, on the group at once as the CLI does
            timed("foot_lock", P.lock_outputs, [p for _, p in items], outs, ck)
            # the plausibility gate, on the group at once as the CLI does
            verdicts = timed("check", P.implausible_many, [p for _, p in items], outs)
            for (job, _), out, wrong in zip(items, outs, verdicts):
                if wrong is not None:
                    refused += 1
                    continue  # the CLI reports it and writes nothing
                timed("write", write_bvh, job.output, out)
                done += 1
                frames += out.n_frames
    return spent, done, frames, refused


if __name__ == "__main__":
    ap = parser(__doc__)
    ap.add_argument("--style", default="old", help="a named style of the checkpoint")
    ap.add_argument("--limit", type=int, default=None, help="the first N files only")
    a = ap.parse_args()
    spent, done, frames, refused = measure(a.style, a.limit)
    total = sum(spent.values())
    print(f"{done} files, {frames} frames ({refused} refused as implausible): {total:.2f} CPU s "
          f"({1e3 * total / max(done, 1):.1f} ms per file)")
    for stage, s in spent.items():
        print(f"  {stage:10s} {s:6.2f} s  {100 * s / total:5.1f}%  {1e3 * s / max(done, 1):5.2f} ms per file")
