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


def cache_file(kind: str, source: str | Path, suffix: str = ".pt") -> Path:
    """A cache file for ``source`` (a checkpoint, say): ``<cache>/<kind>/<stem>-<hash of its path><suffix>``.

    The hash of the resolved path keeps two checkpoints of the same name apart; the file's own
    fingerprint (checked on load) decides whether what is there is still valid."""
    p = Path(source)
    key = hashlib.sha256(str(p.resolve()).encode()).hexdigest()[:12]
    return cache_dir() / kind / f"{p.stem}-{key}{suffix}"
