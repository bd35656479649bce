"""The labelled split an evaluation runs on: training files (for the judges) and the clips scored.

Labels and the split come from ``data.label_files`` (the folder's MANIFEST.tsv, else the file-name
pattern). Files are split as ``msxfer preprocess`` splits them (``data.assign_splits``: the
manifest's column or a hash of the file name, 10% test; the validation files carved from the
training files), so a model's own held-out files are the ones evaluated. The judges train on the
training files proper, never on validation or test files, so one trained panel scores both splits.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from .. import data
from ..bvh import read_bvh
from ..data import DataError, Labelled
from ..motion import Motion

_CONTENT_ID = re.compile(r"_(\d+)_")


@dataclass
class Clip:
    """A labelled test clip. ``content_id`` names the take's action (``01`` = walk_s1 in Xia), finer
    than ``content`` (walk): a style clip for a transfer is taken from another content id."""

    name: str
    style: str
    content: str
    content_id: str
    motion: Motion


@dataclass
class Split:
    root: Path
    train: list[Labelled]
    test: list[Clip]
    source: str  # how the split was decided, for the report
    name: str = "test"  # which split ``test`` holds: "test" or "validation"


def load_split(root: Path, styles: tuple[str, ...] | None = None, pattern: str | None = None,
               split_column: str | None = None, test_fraction: float = 0.1, seed: int = 0,
               split: str = "test") -> Split:
    """Training items and the clips (read) of split ``split`` ("test" or "validation") of the
    labelled folder ``root``, optionally only ``styles``."""
    if split not in ("test", "validation"):
        raise DataError(f"unknown split {split!r} (expected test or validation)")
    root = Path(root)
    if not root.exists():
        raise DataError(f"{root}: no such folder")
    if not root.is_dir():
        raise DataError(f"{root}: not a folder (evaluate needs a labelled folder of BVH files)")
    items = data.label_files(root, pattern, split_column)
    if styles:
        unknown = sorted(set(styles) - {it.style for it in items})
        if unknown:
            raise DataError(f"{root}: no clips of style {', '.join(unknown)}")
        items = [it for it in items if it.style in styles]
    has_split = any(it.split in ("train", "test") for it in items)
    # The same rule as ``preprocess``: the manifest's column, else a hash of the file name.
    splits = data.assign_splits(items, test_fraction, seed)
    source = "manifest split column" if has_split else f"hash of file names ({test_fraction:.0%} test, as preprocess)"
    if split == "validation":
        source = f"validation files carved from the training files ({source})"
    train = [it for it, s in zip(items, splits) if s == "train"]
    test_items = [it for it, s in zip(items, splits) if s == split]
    if not test_items:
        raise DataError(f"{root}: the {split} split is empty")
    if len({it.style for it in test_items}) < 2:
        raise DataError(f"{root}: the {split} split needs clips of at least 2 styles")
    ids = _content_ids(root)
    test = [Clip(_rel(root, it.path), it.style, it.content, ids.get(_rel(root, it.path)) or _id_of(it),
                 read_bvh(it.path)) for it in test_items]
    return Split(root, train, test, source, split)


def _rel(root: Path, path: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return path.name


def _content_ids(root: Path) -> dict[str, str]:
    """``file -> content_id`` from the manifest's ``content_id`` column, when it has one."""
    manifest = root / "MANIFEST.tsv"
    if not manifest.is_file():
        return {}
    rows = [line.split("\t") for line in manifest.read_text(encoding="utf-8").splitlines() if line.strip()]
    head = rows[0]
    if "file" not in head or "content_id" not in head:
        return {}
    fi, ci = head.index("file"), head.index("content_id")
    return {r[fi]: r[ci] for r in rows[1:] if len(r) > max(fi, ci)}


def _id_of(it: Labelled) -> str:
    m = _CONTENT_ID.search(it.path.name)
    return m.group(1) if m else (it.content or it.path.stem)
