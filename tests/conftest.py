"""Shared fixtures: where the shared datasets are, and synthetic BVH files the tests write."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """The tests' caches (judges, ...) go to a temporary folder, never to the user's own cache."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MSXFER_CACHE_DIR", str(tmp_path_factory.mktemp("msxfer-cache")))
    yield
    mp.undo()


def _require(path: Path) -> Path:
    if not path.exists():
        msg = f"shared dataset {path} is absent (it lives beside the project in ../shared/data)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg + "; under CI it must be there")
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return _require(SHARED)


@pytest.fixture(scope="session")
def xia_dir() -> Path:
    return _require(SHARED / "xia")


@pytest.fixture(scope="session")
def wild_dir() -> Path:
    return _require(SHARED / "wild")


@pytest.fixture(scope="session")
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


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """Tests run torch on one thread: the suite's timing does not depend on what else the machine
    runs (two threads next to another job were measured 5 to 28 times slower)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
