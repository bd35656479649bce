"""Reports of ``msxfer transfer --json``: merging the reports of shards (a job array) into one.

A library too big for one machine is styled as ``--shard I/N`` tasks, each writing its own
``--json`` report; a task that is run again skips the outputs it already wrote (unless
``--force``). ``merge`` joins the reports: one row per input file, the later report's row winning,
except that a row skipped because its output existed never hides the row that wrote it.
"""
from __future__ import annotations

import json
from pathlib import Path

STATUSES = ("done", "failed", "skipped")


class ReportError(ValueError):
    """A file that is not a transfer report; the message names it."""


def read_report(path: str | Path) -> list[dict]:
    """The file rows of one ``--json`` report."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ReportError(f"{path}: not a readable JSON report ({type(e).__name__})") from None
    rows = data.get("files") if isinstance(data, dict) else None
    if not isinstance(rows, list) or not all(isinstance(r, dict) and "input" in r and r.get("status") in STATUSES
                                             for r in rows):
        raise ReportError(f"{path}: not an msxfer transfer report (expected the output of transfer --json)")
    return rows


def merge(paths: list[str | Path]) -> dict:
    """One report from many, in the form ``transfer --json`` writes, plus ``reports`` and ``frames``."""
    rows: dict[str, dict] = {}
    for path in paths:
        for row in read_report(path):
            before = rows.get(row["input"])
            if before is not None and row["status"] == "skipped" and before["status"] != "skipped":
                continue  # a rerun that found the output already there
            rows[row["input"]] = row
    files = [rows[k] for k in sorted(rows)]
    counts = {s: sum(r["status"] == s for r in files) for s in STATUSES}
    frames = sum(int(r.get("frames") or 0) for r in files if r["status"] == "done")
    return dict(files=files, **counts, frames=frames, reports=len(paths))


def summary_line(merged: dict) -> str:
    return (f"{len(merged['files'])} files from {merged['reports']} reports: {merged['done']} done, "
            f"{merged['failed']} failed, {merged['skipped']} skipped; {merged['frames']} frames written")
