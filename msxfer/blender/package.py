"""The add-on as the zip that Blender's "Install from Disk" takes (Blender 4.2+ reads its
``blender_manifest.toml``, older ones its ``bl_info``): one folder ``msxfer_blender/`` holding this
package's add-on files. This module only writes the zip and is not part of it."""
from __future__ import annotations

import errno
import os
import zipfile
from importlib import resources
from pathlib import Path

from ..fileio import atomic_path

FOLDER = "msxfer_blender"
FILES = ("__init__.py", "runner.py", "bake.py", "ui.py", "blender_manifest.toml")
_EPOCH = (1980, 1, 1, 0, 0, 0)  # fixed times: the same sources give the same zip, byte for byte


def addon_files() -> dict[str, bytes]:
    """Name inside the zip -> contents, for every file of the add-on."""
    here = resources.files(__package__)
    return {f"{FOLDER}/{name}": here.joinpath(name).read_bytes() for name in FILES}


def manifest_version() -> str:
    """The ``version`` of the shipped ``blender_manifest.toml``."""
    for line in resources.files(__package__).joinpath("blender_manifest.toml").read_text("utf-8").splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "version":
            return value.strip().strip('"')
    raise ValueError("blender_manifest.toml has no version")


def write_addon_zip(path: str | os.PathLike) -> dict:
    """Write the add-on zip to ``path`` (atomically; an existing file is replaced) and return what
    it holds: ``{"output", "version", "files"}``."""
    files = addon_files()
    folder = Path(path).parent
    if not folder.is_dir():  # said of the folder, not of the temporary file beside the output
        raise FileNotFoundError(errno.ENOENT, "no such folder", str(folder))
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, data in files.items():
                info = zipfile.ZipInfo(name, date_time=_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, data)
    return dict(output=str(Path(path)), version=manifest_version(), files=sorted(files))
