"""Transfers of files and folders: planning outputs, worker processes, safe writes, reports.

Rules: an output file appears whole or not at all; an existing output is kept unless ``force``;
an output equal to an input is refused; an output folder inside the input folder is left out of
the scan; symbolic links that lead out of the input folder are not followed; one bad file never
stops the rest.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

from .bvh import BvhError, read_bvh, write_bvh

_WORKER: dict = {}


@dataclass
class Job:
    input: str
    output: str


@dataclass
class Result:
    input: str
    output: str
    status: str  # done / failed / skipped
    frames: int = 0
    seconds: float = 0.0
    error: str = ""
    warning: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class StyleRequest:
    """Where the style comes from: a named style of the checkpoint, or BVH files (pooled)."""

    name: str | None = None
    files: tuple[str, ...] = ()


def _is_within(path: Path, root: Path) -> bool:
    try:
        path.relative_to(root)
        return True
    except ValueError:
        return False


def scan_folder(root: Path, exclude: Path | None = None) -> list[Path]:
    """BVH files under ``root``, sorted; skips ``exclude`` and links that lead outside ``root``."""
    root_real = root.resolve()
    exclude_real = exclude.resolve() if exclude else None
    found = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        d = Path(dirpath)
        if exclude_real and _is_within(d.resolve(), exclude_real):
            dirnames[:] = []
            continue
        dirnames.sort()
        for f in sorted(filenames):
            p = d / f
            if p.suffix.lower() != ".bvh":
                continue
            if p.is_symlink() and not _is_within(p.resolve(), root_real):
                continue
            found.append(p)
    return sorted(found)


def shard(items: list, spec: str | None) -> list:
    """The I-th of N deterministic slices (``spec`` = "I/N", I from 1)."""
    if not spec:
        return items
    try:
        i, n = (int(v) for v in spec.split("/"))
    except ValueError:
        raise ValueError(f"--shard {spec!r}: expected I/N, e.g. 1/4") from None
    if not (n >= 1 and 1 <= i <= n):
        raise ValueError(f"--shard {spec!r}: need 1 <= I <= N")
    return items[i - 1::n]


def plan(content: Path, output: Path, shard_spec: str | None = None) -> list[Job]:
    """Jobs for a file or a folder of contents."""
    if content.is_dir():
        if output.exists() and not output.is_dir():
            raise ValueError(f"{output}: exists and is not a folder (the content is a folder)")
        files = scan_folder(content, exclude=output if _is_within(output.resolve(), content.resolve()) else None)
        if not files:
            raise ValueError(f"{content}: no .bvh files found")
        jobs = [Job(str(f), str(output / f.relative_to(content))) for f in files]
    else:
        out = output / content.name if output.is_dir() else output
        jobs = [Job(str(content), str(out))]
    return shard(jobs, shard_spec)


def check_outputs(jobs: list[Job], inputs: list[str], force: bool) -> list[Result]:
    """Results for jobs that must not run (output is an input, or exists without force)."""
    ins = {os.path.realpath(p) for p in inputs}
    skipped = []
    for j in jobs:
        if os.path.realpath(j.output) in ins:
            skipped.append(Result(j.input, j.output, "failed", error=f"{j.output}: output would overwrite an input"))
        elif os.path.exists(j.output) and not force:
            skipped.append(Result(j.input, j.output, "skipped", error=f"{j.output}: exists (use --force)"))
    return skipped


def _init_worker(checkpoint: str | None, stats, strength: float, threads: int, ck=None,
                 foot_lock: bool = True) -> None:
    import torch

    from .checkpoint import load_checkpoint

    if threads:
        torch.set_num_threads(threads)
    _WORKER.update(ck=ck or load_checkpoint(checkpoint), style=stats, strength=strength, foot_lock=foot_lock)


def resolve_style(style: StyleRequest, ck):
    """Style statistics for a request (raises the library's errors for a bad name or file)."""
    from .transfer import style_from_bank, style_from_motions

    if style.name:
        return style_from_bank(style.name, ck)
    return style_from_motions([(read_bvh(f), f) for f in style.files], ck)


def _run_job(job: Job) -> Result:
    from .transfer import TransferError, transfer

    t0 = time.time()
    try:
        content = read_bvh(job.input)
        with warnings.catch_warnings(record=True) as caught:  # kept with the file's result
            warnings.simplefilter("always")
            out = transfer(content, _WORKER["style"], _WORKER["ck"], _WORKER["strength"], job.input,
                           foot_lock=_WORKER["foot_lock"])
        Path(job.output).parent.mkdir(parents=True, exist_ok=True)
        write_bvh(job.output, out)
        note = " ".join(str(w.message) for w in caught)
        return Result(job.input, job.output, "done", content.n_frames, round(time.time() - t0, 3), warning=note)
    except (BvhError, TransferError, OSError, ValueError) as e:
        msg = " ".join(str(e).split())
        return Result(job.input, job.output, "failed", seconds=round(time.time() - t0, 3), error=msg)


def run_jobs(jobs: list[Job], ck, stats, strength: float, workers: int = 1,
             progress: bool = True, foot_lock: bool = True) -> list[Result]:
    """Run jobs in this process (workers=1) or in worker processes; results in job order.

    ``ck`` is the loaded checkpoint (workers reload it from ``ck.path``); ``stats`` the style."""
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), unit="file", file=sys.stderr, disable=not progress or len(jobs) < 2)
    results: list[Result] = []
    try:
        if workers <= 1 or len(jobs) < 2:
            _init_worker(None, stats, strength, 0, ck, foot_lock)
            for j in jobs:
                results.append(_run_job(j))
                bar.update(1)
            return results
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                    initargs=(ck.path, stats, strength, 1, None, foot_lock)) as pool:
            for r in pool.map(_run_job, jobs):
                results.append(r)
                bar.update(1)
        return results
    finally:
        bar.close()
