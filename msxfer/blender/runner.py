"""The add-on's Blender-free half: finding the msxfer executable, its command lines, running it, and
turning what it prints into one report line.

Nothing here imports ``bpy`` or torch (only the standard library), so the same code runs inside
Blender's own Python and in msxfer's test suite. msxfer runs in a separate process: the add-on
never imports msxfer itself.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

ENV_VAR = "MSXFER_EXECUTABLE"
# variables that Blender's Python may set for itself and that would break the other interpreter
_FOREIGN_ENV = ("PYTHONHOME", "PYTHONPATH", "PYTHONSTARTUP", "PYTHONNOUSERSITE", "PYTHONEXECUTABLE")


class AddonError(Exception):
    """A user-facing failure: its text is the one line the add-on reports."""


def find_executable(preference: str = "", environ: Mapping[str, str] | None = None) -> str:
    """The msxfer executable: the add-on's preference first, then ``MSXFER_EXECUTABLE``, then the
    PATH. A preference or variable that names no runnable file is an error, not skipped, so a typo
    never silently runs another msxfer."""
    environ = os.environ if environ is None else environ
    for value, source in ((preference, "the add-on preference"), (environ.get(ENV_VAR, ""), ENV_VAR)):
        if value.strip():
            found = shutil.which(os.path.expanduser(value.strip()))
            if found is None:
                raise AddonError(f"msxfer executable not found: {value.strip()} (set by {source})")
            return found
    found = shutil.which("msxfer", path=environ.get("PATH", os.defpath))
    if found is None:
        raise AddonError(f"msxfer executable not found: set it in the add-on preferences or {ENV_VAR}, "
                         "or put msxfer on the PATH (looked in all three)")
    return found


def is_clip(style: str) -> bool:
    """A style given as a BVH clip (a path ending in .bvh) rather than a named style."""
    return style.strip().lower().endswith(".bvh")


def style_label(style: str) -> str:
    """The style's short name for the action: the name itself, or a clip's file stem."""
    style = style.strip()
    return Path(style).stem if is_clip(style) else style


def action_name(action: str, style: str) -> str:
    """The new action's name, ``<action>.<style>`` (Blender adds .001 if that name is taken)."""
    return f"{action}.{style_label(style)}"


def check_bone_names(names: Sequence[str]) -> None:
    """Refuse bone names that cannot go through a BVH file: it has no quoting, so a name with a
    space (or none at all) would come back as another name."""
    bad = [n for n in names if not n or any(c.isspace() for c in n)]
    if bad:
        listed = ", ".join(repr(n) for n in bad[:3]) + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
        raise AddonError(f"bone names with spaces cannot go through BVH: {listed}; rename them")


def transfer_command(exe: str, content: str, output: str, style: str, strength: float = 1.0,
                     foot_lock: bool = True, checkpoint: str = "") -> list[str]:
    """The ``msxfer transfer`` command line that styles ``content`` into ``output``; ``style`` is a
    named style or the path of a .bvh clip (which must exist)."""
    style = style.strip()
    if not style:
        raise AddonError("choose a style: a named style of the checkpoint or a .bvh style clip")
    if not math.isfinite(strength):
        raise AddonError(f"strength {strength}: must be a number")
    if is_clip(style):
        if not os.path.isfile(style):
            raise AddonError(f"{style}: style clip not found")
        style_args = [os.path.abspath(style)]
    else:
        style_args = ["--style", style]
    cmd = [exe, "transfer", content, *style_args, "-o", output, "--strength", repr(float(strength)),
           "--foot-lock" if foot_lock else "--no-foot-lock"]
    return cmd + (["--checkpoint", checkpoint.strip()] if checkpoint.strip() else [])


def styles_command(exe: str, checkpoint: str = "") -> list[str]:
    """The ``msxfer styles --json`` command line."""
    return [exe, "styles", "--json"] + (["--checkpoint", checkpoint.strip()] if checkpoint.strip() else [])


def parse_styles(stdout: str) -> list[str]:
    """The named styles in the output of ``msxfer styles --json``."""
    try:
        names = json.loads(stdout)["styles"]
    except (ValueError, KeyError, TypeError):
        raise AddonError("msxfer styles --json: unexpected output") from None
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise AddonError("msxfer styles --json: unexpected output")
    return names


def error_line(stderr: str, returncode: int, names: Mapping[str, str] | None = None) -> str:
    """One report line for a failed run: msxfer's last ``Error:`` line, else the last line it
    printed (a crash's exception), else the exit status. ``names`` maps the temporary files'
    paths to what the user knows them by."""
    for path, name in (names or {}).items():
        stderr = stderr.replace(path, name)
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("Error:")]
    if errors:
        return "msxfer: " + errors[-1][len("Error:"):].strip()
    if lines:
        return "msxfer: " + lines[-1]
    return f"msxfer exited with status {returncode}"


def warning_lines(stderr: str) -> list[str]:
    """msxfer's ``Warning:`` lines, without the prefix."""
    return [line.strip()[len("Warning:"):].strip() for line in stderr.splitlines()
            if line.strip().startswith("Warning:")]


def child_environment(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment for msxfer: this one less the variables that steer a Python interpreter,
    which Blender may have set for its own."""
    environ = os.environ if environ is None else environ
    return {k: v for k, v in environ.items() if k not in _FOREIGN_ENV}


@dataclass
class Finished:
    stdout: str
    stderr: str
    seconds: float


def run(cmd: Sequence[str], tick: Callable[[float], None] | None = None, poll_s: float = 0.1,
        names: Mapping[str, str] | None = None) -> Finished:
    """Run ``cmd`` to its end, calling ``tick(seconds so far)`` every ``poll_s`` while it runs.
    A non-zero exit raises ``AddonError`` with its one report line (``names`` as in ``error_line``)."""
    start = time.perf_counter()
    try:
        proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=child_environment(), stdin=subprocess.DEVNULL)
    except OSError as e:
        raise AddonError(f"{cmd[0]}: cannot run msxfer ({e.strerror or e})") from None
    while True:
        try:
            out, err = proc.communicate(timeout=poll_s)
            break
        except subprocess.TimeoutExpired:
            if tick is not None:
                tick(time.perf_counter() - start)
        except BaseException:  # an interrupt: leave no msxfer behind
            proc.kill()
            proc.wait()
            raise
    if proc.returncode != 0:
        raise AddonError(error_line(err, proc.returncode, names))
    return Finished(out, err, time.perf_counter() - start)


def list_styles(exe: str, checkpoint: str = "") -> list[str]:
    """The checkpoint's named styles, from ``msxfer styles --json``."""
    return parse_styles(run(styles_command(exe, checkpoint)).stdout)
