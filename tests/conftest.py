"""Shared fixtures: where the shared datasets are, and synthetic BVH files the tests write."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


_RUN_STATE: dict = {}


def pytest_configure(config):
    """For the whole run: the tests' caches (judges, ...) go to a temporary folder, never to the
    user's own cache, and torch runs on one thread, so the suite's timing does not depend on what
    else the machine runs (two threads next to another job were measured 5 to 28 times slower).
    The Blender tests run in an interpreter without torch, which has no threads to set."""
    cache = tempfile.mkdtemp(prefix="msxfer-cache-")
    _RUN_STATE.update(cache=cache, env=os.environ.get("MSXFER_CACHE_DIR"), threads=None)
    os.environ["MSXFER_CACHE_DIR"] = cache
    torch = _torch()
    if torch is not None:
        _RUN_STATE["threads"] = torch.get_num_threads()
        torch.set_num_threads(1)


def _torch():
    try:
        import torch
    except ImportError:
        return None
    return torch


def pytest_unconfigure(config):
    if not _RUN_STATE:
        return
    if _RUN_STATE["threads"] is not None:
        _torch().set_num_threads(_RUN_STATE["threads"])
    if _RUN_STATE["env"] is None:
        os.environ.pop("MSXFER_CACHE_DIR", None)
    else:
        os.environ["MSXFER_CACHE_DIR"] = _RUN_STATE["env"]
    shutil.rmtree(_RUN_STATE["cache"], ignore_errors=True)


def _require(path: Path) -> Path:
    if not path.exists():
        msg = f"shared dataset {path} is absent (it lives beside the project in ../shared/data)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + "; under CI it must be there")
        pytest.skip(msg)
    return path


@pytest.fixture(scope="package")
def shared_data() -> Path:
    return _require(SHARED)


@pytest.fixture(scope="package")
def xia_dir() -> Path:
    return _require(SHARED / "xia")


@pytest.fixture(scope="package")
def wild_dir() -> Path:
    return _require(SHARED / "wild")


@pytest.fixture(scope="package")
def bandai_dir() -> Path:
    return _require(SHARED / "bandai-namco-1")


def xia_test_files() -> list[Path]:
    """The 56 files of the standard Aberman test split (empty when the data is absent)."""
    manifest = SHARED / "xia" / "MANIFEST.tsv"
    if not manifest.exists():
        return []
    rows = [line.split("\t") for line in manifest.read_text().splitlines()]
    head = rows[0]
    fi, si = head.index("file"), head.index("aberman_split")
    return [SHARED / "xia" / r[fi] for r in rows[1:] if len(r) > si and r[si] == "test"]
