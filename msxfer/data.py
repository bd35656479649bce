"""Preprocessing: labelled BVH folders -> a clip dataset (``.npz``) with labels, splits and normaliser.

Labels come from a ``MANIFEST.tsv`` in the folder (columns ``file`` and ``style``, optionally
``content`` and a split column such as ``aberman_split``) or from a file-name regular expression
with named groups ``style`` (and optionally ``content``).
"""
from __future__ import annotations

import hashlib
import json
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import features as feat
from .bvh import read_bvh
from .motion import Motion, Skeleton
from .fileio import atomic_path
from .rig.motion_frames import frames_to_payload

DEFAULT_PATTERN = r"(?P<style>[A-Za-z]+)_(?P<content>[0-9]+)_"
SPLIT_COLUMNS = ("split", "aberman_split")
TRAIN, TEST, HELDOUT, VALIDATION = 0, 1, 2, 3
SPLIT_CODES = {"train": TRAIN, "test": TEST, "validation": VALIDATION}


class DataError(ValueError):
    """A dataset problem the user can fix (labels, skeletons, options)."""


@dataclass
class Labelled:
    path: Path
    style: str
    content: str
    split: str | None  # "train" / "test" / None (decided later by fraction)


@dataclass
class ClipDataset:
    """Windows of features. x (N, C, W) and r (N, 4, W) are raw (not normalised)."""

    x: np.ndarray
    r: np.ndarray
    style: np.ndarray  # (N,) index into style_names
    content: np.ndarray  # (N,) index into content_names, -1 unknown
    clip_file: np.ndarray  # (N,) index into files
    split: np.ndarray  # (N,) TRAIN / TEST / HELDOUT / VALIDATION
    files: list[str]
    style_names: list[str]
    content_names: list[str]
    skeleton: Skeleton
    meta: dict = field(default_factory=dict)  # fps, window, stride, tj, holdout, fingerprint, ...
    x_norm: feat.Normaliser | None = None
    r_norm: feat.Normaliser | None = None

    def save(self, path: str | Path) -> None:
        arrays = dict(x=self.x.astype(np.float32), r=self.r.astype(np.float32), style=self.style,
                      content=self.content, clip_file=self.clip_file, split=self.split)
        info = dict(files=self.files, style_names=self.style_names, content_names=self.content_names,
                    skeleton=skeleton_to_dict(self.skeleton), meta=self.meta,
                    x_norm=self.x_norm.to_dict(), r_norm=self.r_norm.to_dict())
        arrays["info"] = np.array(json.dumps(info))
        with atomic_path(path, suffix=".npz") as tmp:  # numpy adds .npz to a name without it
            np.savez_compressed(tmp, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "ClipDataset":
        try:
            with np.load(path, allow_pickle=False) as z:
                info = json.loads(str(z["info"]))
                arrays = {k: z[k] for k in ("x", "r", "style", "content", "clip_file", "split")}
        except (OSError, KeyError, ValueError) as e:
            raise DataError(f"{path}: not an msxfer dataset ({e})") from None
        return cls(**arrays, files=info["files"], style_names=info["style_names"],
                   content_names=info["content_names"], skeleton=skeleton_from_dict(info["skeleton"]),
                   meta=info["meta"], x_norm=feat.Normaliser.from_dict(info["x_norm"]),
                   r_norm=feat.Normaliser.from_dict(info["r_norm"]))

    def subset(self, mask: np.ndarray) -> "ClipDataset":
        pick = {k: getattr(self, k)[mask] for k in ("x", "r", "style", "content", "clip_file", "split")}
        return ClipDataset(**pick, files=self.files, style_names=self.style_names,
                           content_names=self.content_names, skeleton=self.skeleton, meta=self.meta,
                           x_norm=self.x_norm, r_norm=self.r_norm)


def skeleton_to_dict(sk: Skeleton) -> dict:
    return dict(names=list(sk.names), parents=sk.parents.tolist(), offsets=sk.offsets.tolist(),
                channels=[list(c) for c in sk.channels])


def skeleton_from_dict(d: dict) -> Skeleton:
    return Skeleton(tuple(d["names"]), np.asarray(d["parents"], dtype=np.int64),
                    np.asarray(d["offsets"], dtype=np.float64), tuple(tuple(c) for c in d["channels"]))


def find_bvh_files(root: Path) -> list[Path]:
    """BVH files under ``root`` (recursive, sorted, case-insensitive suffix)."""
    if root.is_file():
        return [root]
    return sorted(p for p in root.rglob("*") if p.suffix.lower() == ".bvh" and p.is_file())


def label_files(root: Path, pattern: str | None = None, split_column: str | None = None) -> list[Labelled]:
    """Labels for every BVH file of ``root``: from its MANIFEST.tsv, else from ``pattern``."""
    files = find_bvh_files(root)
    if not files:
        raise DataError(f"{root}: no .bvh files found")
    manifest = root / "MANIFEST.tsv"
    if pattern is None and manifest.is_file():
        return _from_manifest(root, manifest, files, split_column)
    return _from_pattern(files, pattern or DEFAULT_PATTERN)


def _from_manifest(root: Path, manifest: Path, files: list[Path], split_column: str | None) -> list[Labelled]:
    rows = [line.split("\t") for line in manifest.read_text(encoding="utf-8").splitlines() if line.strip()]
    head = rows[0]
    if "file" not in head or "style" not in head:
        raise DataError(f"{manifest}: needs 'file' and 'style' columns (has {', '.join(head)})")
    col = split_column or next((c for c in SPLIT_COLUMNS if c in head), None)
    if split_column and split_column not in head:
        raise DataError(f"{manifest}: no split column {split_column!r} (has {', '.join(head)})")
    table = {r[head.index("file")]: dict(zip(head, r)) for r in rows[1:]}
    # The manifest defines the dataset: files it does not list (a rest pose in _meta/) are left out.
    out = []
    for path in files:
        row = table.get(path.relative_to(root).as_posix()) or table.get(path.name)
        if row is not None:
            out.append(Labelled(path, row["style"], row.get("content", ""), row.get(col) if col else None))
    if not out:
        raise DataError(f"{manifest}: lists none of the {len(files)} .bvh files of {root}")
    return out


def _from_pattern(files: list[Path], pattern: str) -> list[Labelled]:
    try:
        rx = re.compile(pattern)
    except re.error as e:
        raise DataError(f"bad --pattern {pattern!r}: {e}") from None
    if "style" not in rx.groupindex:
        raise DataError(f"--pattern {pattern!r} needs a named group (?P<style>...)")
    out = []
    for path in files:
        m = rx.search(path.name)
        if not m:
            raise DataError(f"{path}: file name does not match the label pattern {pattern!r}")
        content = m.groupdict().get("content") or ""
        out.append(Labelled(path, m.group("style"), content, None))
    return out


def _assign_splits(items: list[Labelled], test_fraction: float, seed: int) -> list[str]:
    """Split per file: the manifest's column, else a deterministic hash of the file name."""
    splits = []
    for it in items:
        if it.split in ("train", "test"):
            splits.append(it.split)
            continue
        splits.append("test" if _name_hash(it.path.name, seed) < test_fraction else "train")
    return splits


def _name_hash(name: str, seed: int) -> float:
    """A number in [0, 1] fixed by the file name and the seed (no RNG state, no file order)."""
    return int(hashlib.sha256(f"{seed}:{name}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF


def assign_splits(items: list[Labelled], test_fraction: float = 0.1, seed: int = 0) -> list[str]:
    """``"train"``, ``"validation"`` or ``"test"`` per file.

    The validation split is carved from the training files, whole files: of every (style, action)
    cell with at least two training files, the one with the lowest name hash. So every style and
    every action that training can teach is in it, every cell keeps a training file, and the
    choice depends on nothing but the names (deterministic, the same on every machine). On Xia that
    is 48 of the 516 training files, about the size of the 56-file test split.
    """
    splits = _assign_splits(items, test_fraction, seed)
    cells: dict[tuple[str, str], list[int]] = {}
    for k, (it, sp) in enumerate(zip(items, splits)):
        if sp == "train":
            cells.setdefault((it.style, it.content), []).append(k)
    for members in cells.values():
        if len(members) >= 2:
            pick = min(members, key=lambda k: (_name_hash(items[k].path.name, seed), items[k].path.name))
            splits[pick] = "validation"
    return splits


def _check_skeletons(motions: list[Motion], items: list[Labelled]) -> Skeleton:
    """The skeleton of most files; the odd ones out are named, whichever file comes first."""
    keys = [(m.skeleton.names, tuple(m.skeleton.parents.tolist())) for m in motions]
    common = max(dict.fromkeys(keys), key=keys.count)
    k_ref = keys.index(common)
    odd = [str(it.path) for k, it in zip(keys, items) if k != common]
    if odd:
        shown = ", ".join(odd[:5]) + (f" and {len(odd) - 5} more" if len(odd) > 5 else "")
        raise DataError(f"mixed skeletons: {len(odd)} file(s) differ from {items[k_ref].path} "
                        f"in joint names or hierarchy: {shown}")
    return motions[k_ref].skeleton


def windows(n: int, window: int, stride: int) -> list[int]:
    """Start frames of the windows of a clip of ``n`` frames (the last one flush with the end)."""
    if n < window:
        return []
    starts = list(range(0, n - window + 1, stride))
    if starts[-1] != n - window:
        starts.append(n - window)
    return starts


def pad_reflect(motion: Motion, length: int) -> Motion:
    """``motion`` extended to ``length`` frames by playing it back and forth (ping-pong).

    Half of the Xia files are shorter than one 32-frame window at 30 fps. Playing a clip backwards
    keeps each channel's distribution over time, which is what AdaIN's style statistics measure,
    where holding the last pose would add stillness that is not in the style.
    """
    idx = np.arange(motion.n_frames)
    cycle = np.concatenate([idx, idx[-2:0:-1]]) if motion.n_frames > 2 else idx
    reps = -(-length // len(cycle))
    pick = np.tile(cycle, reps)[:length]
    return motion.copy(rotations=motion.rotations[pick], translations=motion.translations[pick])


def preprocess(data_dirs: list[Path], fps: float = 30.0, window: int = 32, stride: int = 8,
               holdout_styles: tuple[str, ...] = (), pattern: str | None = None,
               split_column: str | None = None, test_fraction: float = 0.1, seed: int = 0,
               progress: bool = True, holdout_contents: tuple[str, ...] = (), reading: str = "frames") -> ClipDataset:
    """Turn labelled BVH folders into a ``ClipDataset`` (normaliser fitted on the training split).

    ``holdout_styles`` / ``holdout_contents``: training files of these styles or actions are kept
    out of training (split HELDOUT), so a checkpoint can be measured on a style or an action it
    never saw; validation and test files stay what they are. ``reading`` "motion": the clips read
    by motion frames (``read_by_motion``), and the checkpoint trained on them reads every file so;
    "frames": by motion frames on every frame (``rig.motion_frames.world_frames``)."""
    items = [it for d in data_dirs for it in label_files(Path(d), pattern, split_column)]
    motions = []
    for it in tqdm(items, desc="reading", unit="file", disable=not progress, file=sys.stderr):
        motions.append(read_bvh(it.path))
    skeleton = _check_skeletons(motions, items)
    splits = assign_splits(items, test_fraction, seed)
    training = [sp == "train" and it.style not in holdout_styles and it.content not in holdout_contents
                for it, sp in zip(items, splits)]
    frames = None
    if reading in ("motion", "frames"):
        motions, frames = read_by_motion(motions, training, [str(it.path) for it in items], reading == "frames")
    motions = [feat.resample(m, fps) for m in motions]
    tj = feat.trajectory_joint(skeleton)
    styles = sorted({it.style for it in items})
    unknown = sorted(set(holdout_styles) - set(styles))
    if unknown:
        raise DataError(f"--holdout-style {', '.join(unknown)}: not a style of this data "
                        f"(styles: {', '.join(styles)})")
    contents = sorted({it.content for it in items if it.content})
    unknown = sorted(set(holdout_contents) - set(contents))
    if unknown:
        raise DataError(f"--holdout-content {', '.join(unknown)}: not an action of this data "
                        f"(actions: {', '.join(contents) or 'none labelled'})")
    cols = {k: [] for k in ("x", "r", "style", "content", "clip_file", "split")}
    skipped = []
    for k, (it, m, sp) in enumerate(zip(items, motions, splits)):
        if window // 2 <= m.n_frames < window:
            m = pad_reflect(m, window)
        x, r, _ = feat.motion_to_features(m, tj)
        starts = windows(m.n_frames, window, stride)
        if not starts:
            skipped.append(it.path.name)
        # validation before held out: the validation files are the same with or without a holdout
        held = it.style in holdout_styles or it.content in holdout_contents
        code = SPLIT_CODES[sp] if sp != "train" else (HELDOUT if held else TRAIN)
        for s in starts:
            cols["x"].append(x[:, s:s + window])
            cols["r"].append(r[:, s:s + window])
            cols["style"].append(styles.index(it.style))
            cols["content"].append(contents.index(it.content) if it.content else -1)
            cols["clip_file"].append(k)
            cols["split"].append(code)
    if not cols["x"]:
        raise DataError(f"no file is at least {window // 2} frames long at {fps:g} fps")
    arr = {k: np.asarray(v) for k, v in cols.items()}
    train = arr["split"] == TRAIN
    if not train.any():
        raise DataError("the training split is empty")
    meta = dict(fps=fps, window=window, stride=stride, tj=tj, pad_short="reflect", holdout_styles=list(holdout_styles),
                holdout_contents=list(holdout_contents), skipped_short=skipped,
                fingerprint=_fingerprint(items, fps, window, stride, holdout_styles, "validation split 1",
                                         *(("motion frames 1",) if frames is not None else ()),
                                         *(("per frame 1",) if reading == "frames" and frames is not None else ()),
                                         *(("contents",) + tuple(holdout_contents) if holdout_contents else ())),
                validation_files=[it.path.name for it, sp in zip(items, splits) if sp == "validation"],
                sources=[str(Path(d)) for d in data_dirs], motion_frames=frames_to_payload(frames))
    return ClipDataset(**arr, files=[str(it.path) for it in items], style_names=styles,
                       content_names=contents, skeleton=skeleton, meta=meta,
                       x_norm=feat.Normaliser.fit(arr["x"][train]),
                       r_norm=feat.Normaliser.fit(arr["r"][train]))


def read_by_motion(motions: list[Motion], training: list[bool], names: list[str], per_frame: bool = False
                   ) -> tuple[list[Motion], dict[int, np.ndarray] | None]:
    """The clips as a transfer reads them: the skeleton's motion frames fitted on the ``training``
    clips (``rig.motion_frames``; ``per_frame``: of the per-frame reading), then every clip mapped
    onto its own skeleton by them, as ``transfer`` maps every file. A skeleton without joint roles,
    or one the rig cannot read (a rest pose that does not stand, as Bandai-Namco's), is read as it
    is (None): its checkpoint then reads files by their rest pose."""
    from .rig import RigError, find_roles, fit_rig
    from .rig.motion_frames import fit_checkpoint_frames

    sk = motions[0].skeleton
    try:
        roles = find_roles(sk)
    except RigError:
        return motions, None
    frames = fit_checkpoint_frames([m for m, t in zip(motions, training) if t] or motions, roles, per_frame)
    fill = _mean_rotations([m for m, t in zip(motions, training) if t] or motions)
    try:
        out = [fit_rig(m, sk, fill, None, name, frames).onto(m) if m.n_frames else m for m, name in zip(motions, names)]
    except RigError:
        return motions, None
    return out, frames


def _mean_rotations(motions: list[Motion]) -> np.ndarray:
    """``(J, 4)``: each joint's mean local rotation over ``motions`` (signs aligned, normalised)."""
    q = np.concatenate([m.rotations for m in motions], axis=0)
    q = q * np.where(np.sum(q * q[:1], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    mean = q.mean(axis=0)
    return mean / np.maximum(np.linalg.norm(mean, axis=-1, keepdims=True), 1e-12)


def _fingerprint(items: list[Labelled], *params) -> str:
    h = hashlib.sha256(repr(params).encode())
    for it in items:
        h.update(f"{it.path.name}:{it.style}:{it.content}:{it.path.stat().st_size}\n".encode())
    return h.hexdigest()[:16]


__all__ = ["ClipDataset", "DataError", "preprocess", "label_files", "find_bvh_files"]
