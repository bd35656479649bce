"""What the benchmark scripts share, so that each script is only its measurement: where the data
lies, the Xia files of a split, the usual options, the checkpoint with a split and the evaluation's
judging panel, the style clip ``evaluate`` gives each content, one torch thread, timers and a table.

The scripts run as ``python benchmarks/NAME.py`` (this folder is then on ``sys.path``) with the
msxfer of the environment (``pip install -e .`` of this tree; ``PYTHONPATH=SRC`` for another).
msxfer is imported inside the functions here, so a script that runs another source tree in a
process of its own (``--compare``) gets that tree's.
"""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]  # the repository
DATA = ROOT.parent / "shared" / "data"
XIA = DATA / "xia"
WILD = DATA / "wild"
# a content re-expressed on another rig (``msxfer.rig.reexpress``): Mixamo names, A-pose arms, centimetres
MIXAMO_CM = dict(names="mixamo", axes="apose", scale=7.0)


def manifest_files(data: Path = XIA, split: str | None = None) -> list[Path]:
    """The files of ``data``'s MANIFEST.tsv in its order; of one ``aberman_split`` ("test", "train")
    when given."""
    rows = [r.split("\t") for r in (data / "MANIFEST.tsv").read_text().splitlines()]
    fi, si = rows[0].index("file"), rows[0].index("aberman_split")
    return [data / r[fi] for r in rows[1:] if split is None or r[si] == split]


def parser(doc: str, *, data: bool = False, checkpoint: bool = False, split: str | None = None
           ) -> argparse.ArgumentParser:
    """An argument parser that shows the script's docstring ``doc`` for ``--help``, with ``--data``
    (a labelled folder, default ../shared/data/xia), ``--checkpoint`` (default: the shipped one) and
    ``--split`` (default ``split``) as asked."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    if data:
        ap.add_argument("--data", type=Path, default=XIA, help="labelled BVH folder (default: %(default)s)")
    if checkpoint:
        ap.add_argument("--checkpoint", default=None, help="default: the shipped checkpoint")
    if split is not None:
        ap.add_argument("--split", default=split, choices=["validation", "test"], help="default: %(default)s")
    return ap


def single_thread() -> None:
    """One torch thread: two threads beside other jobs on a shared machine were measured many times slower."""
    import torch

    torch.set_num_threads(1)


def split_and_checkpoint(data: Path = XIA, split: str = "test", checkpoint: str | None = None):
    """The ``Split`` of ``data`` (its training items, and the clips of ``split`` read) and the
    checkpoint (default: the shipped one)."""
    from msxfer.checkpoint import load_checkpoint
    from msxfer.evaluation.dataset import load_split

    return load_split(Path(data), split=split), load_checkpoint(checkpoint)


def training_reader(split, log: Callable[[str], None] | None = None) -> Callable[[], list]:
    """A function that reads ``split``'s training files (once, on the first call; ``log`` says so)."""
    kept: list = []

    def read() -> list:
        if not kept:
            from msxfer.bvh import read_bvh

            if log is not None:
                log(f"judge: reading {len(split.train)} training files")
            kept.append([read_bvh(it.path) for it in split.train])
        return kept[0]
    return read


def panel(split, ck, read: Callable[[], list] | None = None, log: Callable[[str], None] = lambda s: None) -> list:
    """``evaluate``'s panel of judges for ``split`` (``evaluation.panel.build_panel``): trained on its
    training files (read by ``read``, default ``training_reader``, only if a judge is not cached)."""
    from msxfer.evaluation.panel import build_panel
    from msxfer.judge import JudgeConfig, judge_path

    return build_panel(split, judge_path(ck.path, split.train), JudgeConfig(), read or training_reader(split, log), log)


def style_pairs(clips: list, seed: int = 0) -> tuple[dict[tuple[int, str], int], list[str]]:
    """The style clip ``evaluate`` gives each (content index, style), another content of that style
    (``evaluation.transfers.choose_style_clips``), and the styles of ``clips``, sorted."""
    from msxfer.evaluation.transfers import choose_style_clips

    return choose_style_clips(clips, seed), sorted({c.style for c in clips})


def seconds(fn: Callable[[], object]) -> float:
    """Wall seconds of one call of ``fn``."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def children_cpu() -> float:
    """CPU seconds (user and system) of this process's finished children, their workers included: a
    figure that time stolen by a busy host does not inflate."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def print_table(rows: list[tuple]) -> None:
    """``rows`` (the first a header) as aligned columns: the first left-aligned, the others right."""
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(rows[0]))]
    for k, row in enumerate(rows):
        print("  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w) for i, (c, w) in enumerate(zip(row, widths))))
        if k == 0:
            print("  ".join("-" * w for w in widths))
