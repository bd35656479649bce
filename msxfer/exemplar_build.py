"""Building a checkpoint's exemplar bank (``msxfer exemplars``) from a labelled folder of BVH files.

The files are split as ``preprocess`` and ``evaluate`` split them (``data.assign_splits``); of the
training files proper (no validation or test file, no style or action the checkpoint held out),
half of each (style, action) cell goes to the bank (``exemplars.split_files``). The other half is
what ``evaluate`` trains its judges on, so that no judge has seen an exemplar.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from . import data
from .bvh import read_bvh
from .checkpoint import Checkpoint
from .exemplars import MIN_FRAMES, Exemplar, ExemplarBank, pose_features, split_files
from .pipeline import TransferError, encode_many, prepare


def bank_files(root: Path, ck: Checkpoint, pattern: str | None = None, split_column: str | None = None,
               test_fraction: float = 0.1, seed: int = 0) -> tuple[list[data.Labelled], list[data.Labelled]]:
    """The bank's files and the other training files of the labelled folder ``root``."""
    items = data.label_files(Path(root), pattern, split_column)
    splits = data.assign_splits(items, test_fraction, seed)
    held_s, held_c = set(ck.extra.get("holdout_styles", [])), set(ck.extra.get("holdout_contents", []))
    train = [it for it, s in zip(items, splits) if s == "train"]
    usable = [it for it in train if it.style not in held_s and it.content not in held_c and it.content]
    bank, _ = split_files(usable)
    chosen = {it.path for it in bank}
    return bank, [it for it in train if it.path not in chosen]


def build_bank(ck: Checkpoint, items: list[data.Labelled], log: Callable[[str], None] = lambda s: None,
               motions: list | None = None) -> tuple[ExemplarBank, list[str]]:
    """The bank of ``items``' clips encoded by ``ck`` (``motions``: the clips already read), and the
    files left out (unreadable, too short, or of a style the checkpoint does not know), each with why."""
    known = set(ck.style_names)
    out, skipped = [], []
    for k, it in enumerate(items):
        if it.style not in known:
            skipped.append(f"{it.path.name}: style {it.style} is not the checkpoint's")
            continue
        try:
            p = prepare(read_bvh(it.path) if motions is None else motions[k], ck, it.path.name)
        except (TransferError, ValueError) as e:  # an unreadable file (BvhError) is a ValueError
            skipped.append(f"{it.path.name}: {e}")
            continue
        z = encode_many(ck, [(p.x, p.r)])[0].double().numpy()
        if z.shape[1] < MIN_FRAMES:
            skipped.append(f"{it.path.name}: too short")
            continue
        out.append(Exemplar(it.style, it.content, it.path.name, z.astype("float32"), pose_features(p.resampled)))
        if (k + 1) % 50 == 0:
            log(f"exemplars: {k + 1} of {len(items)} files")
    return ExemplarBank(out), skipped

