"""Where msxfer keeps what it derives (judges of an evaluation, ...): the user's cache directory.

``MSXFER_CACHE_DIR`` wins; else ``$XDG_CACHE_HOME/msxfer`` (Linux and other POSIX), ``~/Library/Caches/msxfer``
(macOS) or ``%LOCALAPPDATA%\\msxfer\\Cache`` (Windows), the platforms' own conventions. Nothing is ever
written beside a checkpoint, into the repository or into site-packages.
"""
from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from typing import Callable, TypeVar

T = TypeVar("T")


def cache_dir() -> Path:
    """The user's cache directory for msxfer (not created here)."""
    env = os.environ.get("MSXFER_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "msxfer" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "msxfer"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "msxfer"


def cache_file(kind: str, source: str | Path, suffix: str = ".pt", key: str | None = None) -> Path:
    """A cache file for ``source`` (a checkpoint, say): ``<cache>/<kind>/<stem>-<hash><suffix>``, the
    hash of ``key`` (default: the resolved path of ``source``).

    The hash of the resolved path keeps two checkpoints of the same name apart; the file's own
    fingerprint (checked on load) decides whether what is there is still valid."""
    p = Path(source)
    key = hashlib.sha256((str(p.resolve()) if key is None else key).encode()).hexdigest()[:12]
    return cache_dir() / kind / f"{p.stem}-{key}{suffix}"


def load_or_build(path: Path | None, load: Callable[[Path], T | None], build: Callable[[], T],
                  save: Callable[[T, Path], None], log: Callable[[str], None], label: str) -> tuple[T, str]:
    """What is cached at ``path`` when ``load`` accepts it (its own fingerprint check), else what
    ``build`` makes, saved when possible. Returns it and what happened: ``"reused"``, ``"trained"``,
    ``"trained (not cached)"`` or ``"trained (not cached: why)"``: an unwritable cache keeps it in memory."""
    if path is not None:
        found = load(path)
        if found is not None:
            log(f"{label}: reusing {path}")
            return found, "reused"
    made = build()
    if path is None:
        return made, "trained (not cached)"
    try:
        save(made, path)
    except OSError as e:
        log(f"{label}: cannot write {path} ({e.strerror or e}); keeping it in memory")
        return made, f"trained (not cached: {e.strerror or e})"
    log(f"{label}: saved {path} ({getattr(made, 'info', {}).get('seconds', '?')} s)")
    return made, "trained"
