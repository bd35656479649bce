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
from dataclasses import asdict, dataclass, field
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
    held: list[str] = field(default_factory=list)  # joints kept as the content's own (``pipeline.held_joints``)
    target: str = ""  # what AdaIN aimed at (``pipeline.ALIGNED`` or ``WHOLE_CLIP``, and why)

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


def _warm(checkpoint: str | None) -> None:
    """A worker's start, while the parent process starts too: torch and the pipeline imported, one
    thread, and the checkpoint loaded when it can be (a bad one is the parent's error to report)."""
    import torch

    torch.set_num_threads(1)
    from . import pipeline  # noqa: F401
    from .checkpoint import load_checkpoint

    try:
        _WORKER["ck"] = load_checkpoint(checkpoint)
    except Exception:  # noqa: BLE001 - the parent loads it too, and says what is wrong
        _WORKER.pop("ck", None)


def _configure(setup: tuple) -> None:
    """Take a task's ``(checkpoint path, stats, strength, foot_lock, joint_map)``: the checkpoint is
    loaded again only if it is another file than the one loaded at start."""
    path, stats, strength, foot_lock, joint_map = setup
    ck = _WORKER.get("ck")
    if ck is None or ck.path != path:
        from .checkpoint import load_checkpoint

        ck = load_checkpoint(path)
    _WORKER.update(ck=ck, style=stats, strength=strength, foot_lock=foot_lock, joint_map=joint_map)


class Workers:
    """``n`` worker processes, started before the work is known, so that they import torch while
    this process does the same (``msxfer transfer`` starts them before it loads anything)."""

    def __init__(self, n: int, checkpoint: str | None = None):
        self.n = n
        self.pool = cf.ProcessPoolExecutor(n, mp_context=mp.get_context("spawn"), initializer=_warm,
                                           initargs=(checkpoint,)) if n > 0 else None
        # the pool starts a process per task submitted while none is idle: one task each starts them all
        self.up = [self.pool.submit(_ready) for _ in range(n)] if self.pool else []
        self.idle = False  # every task given to them has ended (``run_jobs`` sets it)

    def close(self) -> None:
        """End the workers; those still starting, or with nothing left to do, are stopped rather
        than waited for (a worker's own exit, torch's teardown, takes 0.3-0.4 s)."""
        if self.pool is None:
            return
        if self.idle or not all(f.done() for f in self.up):
            _stop_workers(self.pool)
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pool = None

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def extra_workers(jobs: list[Job], workers: int) -> int:
    """How many worker processes beside this one a run of ``jobs`` with ``--jobs workers`` uses:
    one per group at most."""
    return max(0, min(workers, len(groups(jobs, workers))) - 1) if workers > 1 else 0


def resolve_style(style: StyleRequest, ck, joint_map: dict | None = None):
    """Style statistics for a request (raises the library's errors for a bad name or file)."""
    from .pipeline import style_from_bank, style_from_motions

    if style.name:
        return style_from_bank(style.name, ck)
    return style_from_motions([(read_bvh(f), f) for f in style.files], ck, joint_map)


GROUP_FILES = 32  # files styled together: the flow runs on them as one batch
GROUP_BYTES = 64 << 20  # ... unless they are large: a group holds at most this much BVH text


TAIL_FILES = 8  # with several processes, the last groups hold this many files: they finish together


def groups(jobs: list[Job], workers: int = 1) -> list[list[Job]]:
    """Consecutive jobs in groups of at most ``GROUP_FILES`` files and ``GROUP_BYTES`` of input; with
    ``workers`` > 1 processes the last ``2 * workers`` groups are cut into groups of ``TAIL_FILES``,
    so that no process is left with a whole group (half a second of one process's work on Xia
    clips) while the others wait.

    A clip's result does not depend on its group (``MPFN.encode_batch``), so outputs are the same
    to the byte with any grouping, and so with any ``--jobs``."""
    out: list[list[Job]] = []
    size = 0
    for j in jobs:
        try:
            n = os.path.getsize(j.input)
        except OSError:
            n = 0  # reported when it is read
        if not out or len(out[-1]) >= GROUP_FILES or (size + n > GROUP_BYTES and out[-1]):
            out.append([])
            size = 0
        out[-1].append(j)
        size += n
    if workers > 1:
        cut = max(0, len(out) - 2 * workers)
        out = out[:cut] + [g[i:i + TAIL_FILES] for g in out[cut:] for i in range(0, len(g), TAIL_FILES)]
    return out


def _failed(job: Job, seconds: float, e: BaseException) -> Result:
    return Result(job.input, job.output, "failed", seconds=round(seconds, 3), error=" ".join(str(e).split()))


def _run_group(group: list[Job], setup: tuple | None = None) -> list[Result]:
    """Style a group of files: each read and prepared alone, the flow, the foot lock and the
    plausibility check on all at once, each finished and written alone. One bad file fails alone;
    its warnings stay with its own result, and its seconds are its own: its reading, preparing,
    finishing and writing, and its share of each pass over the group (they add up to the group's
    time). A worker's task carries its ``setup`` (``_configure``)."""
    from .pipeline import (ALIGNED, TransferError, held_joints, implausible_many, lock_outputs,
                           prepare, restyle_whole_clip, styled, stylize, warn_unlocked)

    if setup is not None:
        _configure(setup)
    ck, errors = _WORKER["ck"], (BvhError, TransferError, OSError, ValueError)
    results: dict[int, Result] = {}
    spent = dict.fromkeys(range(len(group)), 0.0)  # each file's own seconds so far

    def shared(members: list[int], t0: float) -> None:  # a pass over ``members`` begun at t0, in equal parts
        for k in members:
            spent[k] += (time.time() - t0) / len(members)

    ready = []  # (index, job, prepared, warnings)
    for k, job in enumerate(group):
        t0 = time.time()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                item = prepare(read_bvh(job.input), ck, job.input, _WORKER.get("joint_map"))
            ready.append((k, job, item, list(caught)))
        except errors as e:
            results[k] = _failed(job, time.time() - t0, e)
        spent[k] = time.time() - t0
    t0 = time.time()
    try:
        decoded = stylize([r[2] for r in ready], _WORKER["style"], ck, _WORKER["strength"]) if ready else []
    except errors as e:  # the whole batch failed: every file in it says why
        shared([r[0] for r in ready], t0)
        for k, job, _, _ in ready:
            results[k] = _failed(job, spent[k], e)
        ready, decoded = [], []
    shared([r[0] for r in ready], t0)
    finished = []  # (index, job, item, output, warnings)
    for n, (k, job, item, caught) in enumerate(ready):
        t0 = time.time()
        dec, decoded[n] = decoded[n], None  # each decoding freed once finished (a long take's: 65 MB)
        try:
            with warnings.catch_warnings(record=True) as more:
                warnings.simplefilter("always")
                finished.append((k, job, item, styled(item, dec, ck), caught + list(more)))
        except errors as e:
            results[k] = _failed(job, spent[k] + time.time() - t0, e)
        spent[k] += time.time() - t0
    if _WORKER["foot_lock"] and finished:  # the group's feet locked in one pass; a file's error or warning its own
        t0 = time.time()
        infos = lock_outputs([f[2] for f in finished], [f[3] for f in finished], ck, catch=errors)
        shared([f[0] for f in finished], t0)
        for (k, job, item, _, caught), info in zip(finished, infos):
            if isinstance(info, BaseException):
                results[k] = _failed(job, spent[k], info)
                continue
            with warnings.catch_warnings(record=True) as more:
                warnings.simplefilter("always")
                warn_unlocked(item, info)
            caught += list(more)
        finished = [f for f in finished if f[0] not in results]
    # the plausibility check of the whole group in one pass (``implausible_many``), then each written alone
    t0 = time.time()
    verdicts = implausible_many([f[2] for f in finished], [f[3] for f in finished])
    if finished:
        shared([f[0] for f in finished], t0)
    for (k, job, item, out, caught), wrong in zip(finished, verdicts):
        if wrong is not None and item.target == ALIGNED:  # the whole-clip rule alone, before refusing
            t0 = time.time()
            try:
                with warnings.catch_warnings(record=True) as more:
                    warnings.simplefilter("always")
                    out, wrong = restyle_whole_clip(item, _WORKER["style"], ck, _WORKER["strength"],
                                                    _WORKER["foot_lock"]), None
                caught += list(more)
            except errors as e:  # ImplausibleError among them: refused after all
                wrong = e
            spent[k] += time.time() - t0
        results[k] = _failed(job, spent[k], wrong) if wrong is not None else _write_one(
            job, out, caught, spent[k], held_joints(item, ck), item.target)
    return [results[k] for k in range(len(group))]


def _write_one(job: Job, out, caught: list, spent: float, held: list[str], target: str = "") -> Result:
    """Write one output; its result's seconds are ``spent`` and the writing's, ``held`` its held joints."""
    t0 = time.time()
    try:
        Path(job.output).parent.mkdir(parents=True, exist_ok=True)
        write_bvh(job.output, out)
    except (BvhError, OSError, ValueError) as e:
        return _failed(job, spent + time.time() - t0, e)
    note = " ".join(str(w.message) for w in caught)
    return Result(job.input, job.output, "done", out.n_frames, round(spent + time.time() - t0, 3), warning=note,
                  held=held, target=target)


def run_jobs(jobs: list[Job], ck, stats, strength: float, workers: int = 1,
             progress: bool = True, foot_lock: bool = True, joint_map: dict | None = None,
             started: Workers | None = None) -> list[Result]:
    """Run jobs in this process and ``workers - 1`` worker processes; results in job order.

    ``ck`` is the loaded checkpoint (workers load it from ``ck.path``, once each); ``stats`` the
    style; ``started``: workers already started (``Workers``, ``extra_workers(jobs, workers)`` of
    them), used instead of starting new ones, and left for the caller to close. Jobs go in
    ``groups``, the unit of work, which this process and the workers take in turn as each finishes
    one: this process works too rather than wait, from the start, while the workers are still
    importing torch. Every process computes with one thread: throughput comes from processes, and
    several threads per process contend with whatever else the machine runs (measured: alone, two
    threads are 14% faster on two idle cores, and up to 35% slower when the host takes the second).
    A group's result is the same whoever computes it and with any thread count (measured: the same
    bytes with 1, 2, 4 and 8 threads)."""
    import torch
    from tqdm import tqdm

    extra = started.n if started is not None else extra_workers(jobs, workers)
    parts = groups(jobs, extra + 1)
    bar = tqdm(total=len(jobs), unit="file", file=sys.stderr, disable=not progress or len(jobs) < 2)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    _WORKER.update(ck=ck, style=stats, strength=strength, foot_lock=foot_lock, joint_map=joint_map)
    try:
        setup = (ck.path, stats, strength, foot_lock, joint_map)  # what each worker's task carries
        if extra == 0:
            done = [_run_group(g) for g in _counted(parts, bar)]
        elif started is not None:
            done = _run_shared(parts, started, setup, bar)
        else:
            with Workers(extra, ck.path) as own:
                done = _run_shared(parts, own, setup, bar)
        return [r for rs in done for r in rs]
    finally:
        torch.set_num_threads(threads)
        bar.close()


def _stop_workers(pool) -> None:
    """End workers that are still importing torch once this process has done every group, rather
    than wait for them to start (a small folder would pay their start-up), or that have nothing
    left to do, rather than wait for their exit. ``_processes`` is the executor's own table;
    without it the workers are simply waited for."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.kill()


def _ready() -> None:
    """A worker's first task: it is up once it has run its initializer."""


def _counted(parts: list[list[Job]], bar):
    for g in parts:
        yield g
        bar.update(len(g))


def _run_shared(parts: list[list[Job]], workers: Workers, setup: tuple, bar) -> list[list[Result]]:
    """Groups taken in turn by this process and the ``workers``, each as soon as it is up. A group
    whose worker died is done here instead, so nothing is lost or left waiting."""
    import threading

    results: list[list[Result] | None] = [None] * len(parts)
    lock, todo = threading.Lock(), list(range(len(parts)))[::-1]
    finished = threading.Event()
    pending = [workers.n]
    pool, pool_ok = workers.pool, [True]

    def take() -> int | None:
        with lock:
            return todo.pop() if todo else None

    def give_back(index: int) -> None:  # a worker died or the pool broke: this process does the group
        with lock:
            todo.append(index)
            pool_ok[0] = False

    def feed(future=None, index=None) -> None:  # runs in the pool's own thread as a task ends
        if future is not None and index is not None:
            try:
                results[index] = future.result()
                bar.update(len(parts[index]))
            except BaseException:
                give_back(index)
        while (i := take() if pool_ok[0] else None) is not None:
            try:
                f = pool.submit(_run_group, parts[i], setup)
            except BaseException:
                give_back(i)
                continue
            f.add_done_callback(lambda fut, i=i: feed(fut, i))
            return
        with lock:  # this chain of tasks has ended
            pending[0] -= 1
            if pending[0] == 0:
                finished.set()

    for up in workers.up:  # a worker takes a group only once it is up (a small folder may be done first)
        up.add_done_callback(lambda fut: feed())
    while (i := take()) is not None:
        results[i] = _run_group(parts[i])
        bar.update(len(parts[i]))
    with lock:  # everything was taken: a worker still starting up will get nothing to do
        pool_ok[0] = False
        idle = all(r is not None for r in results)
    if idle:
        _stop_workers(pool)
    finished.wait()
    while (i := take()) is not None:  # groups given back by a worker that died
        results[i] = _run_group(parts[i])
        bar.update(len(parts[i]))
    workers.idle = True  # each task's files were written and closed before its result came back
    return results  # type: ignore[return-value]
