"""Time the Blender add-on against the command line alone, on a 10-second, 30 fps action.

    MSXFER_EXECUTABLE=/path/to/msxfer python benchmarks/blender_addon.py [--repeat 5]

Run it with Python that has the bpy module (pip install bpy==5.0.1, Python 3.11). The action is
examples/walk.bvh imported into a 30 fps scene one BVH frame per scene frame (a slow walk) and cut
to frames 1-300. It times ``msxfer.style_action`` (style "old") from the call to the new action,
and within it the msxfer run, then ``msxfer transfer`` alone on the very file the add-on exports.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _setup(bpy, exe: str, tmp: Path):
    subprocess.run([exe, "blender-addon", "-o", str(tmp / "addon.zip")], check=True, capture_output=True)
    bpy.ops.extensions.package_install_files(filepath=str(tmp / "addon.zip"), repo="user_default",
                                             enable_on_install=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 30, 1.0
    bpy.ops.import_anim.bvh(filepath=str(EXAMPLES / "walk.bvh"), use_fps_scale=False, update_scene_fps=False)
    obj = bpy.context.active_object
    action = obj.animation_data.action
    action.use_frame_range, action.frame_start, action.frame_end = True, 1, 300
    return obj, action


def _time_operator(bpy, obj, action, ui) -> tuple[float, float]:
    """Seconds from the call to the new action, and of them the msxfer run."""
    inner = []
    run = ui.runner.run

    def timed(*args, **kw):
        t = time.perf_counter()
        try:
            return run(*args, **kw)
        finally:
            inner.append(time.perf_counter() - t)

    ui.runner.run = timed
    try:
        t = time.perf_counter()
        assert bpy.ops.msxfer.style_action(style="old") == {"FINISHED"}
        total = time.perf_counter() - t
    finally:
        ui.runner.run = run
    new = obj.animation_data.action
    assert new != action and tuple(new.frame_range) == (1.0, 300.0)
    obj.animation_data.action = action
    obj.animation_data.action_slot = action.slots[0]
    bpy.data.actions.remove(new)
    return total, inner[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    exe = shutil.which(os.environ.get("MSXFER_EXECUTABLE") or "msxfer")
    if exe is None:
        sys.exit("no msxfer executable: set MSXFER_EXECUTABLE")
    tmp = Path(tempfile.mkdtemp(prefix="msxfer-timing-"))
    os.environ["BLENDER_USER_RESOURCES"] = str(tmp / "blender-user")  # read when bpy loads
    os.environ["MSXFER_EXECUTABLE"] = exe
    import bpy

    obj, action = _setup(bpy, exe, tmp)
    ui = sys.modules["bl_ext.user_default.msxfer_blender.ui"]
    content = tmp / "content.bvh"
    with bpy.context.temp_override(object=obj, active_object=obj):
        bpy.ops.export_anim.bvh(filepath=str(content), frame_start=1, frame_end=300)
    button, cli = [], []
    for i in range(args.repeat):  # in turns, so that the machine's load falls on both alike
        button.append(_time_operator(bpy, obj, action, ui))
        t = time.perf_counter()
        subprocess.run([exe, "transfer", str(content), "--style", "old", "-o", str(tmp / f"out{i}.bvh")], check=True,
                       capture_output=True)
        cli.append(time.perf_counter() - t)
    shutil.rmtree(tmp)

    def stat(values) -> str:
        return f"{statistics.median(values):.2f} s (best {min(values):.2f}; runs: {', '.join(f'{v:.2f}' for v in values)})"

    print(f"Blender {bpy.app.version_string} (bpy module), {len(obj.data.bones)} bones, 300 frames at 30 fps, "
          f"median of {args.repeat}")
    print(f"button to new action: {stat([b[0] for b in button])}")
    print(f"  of which msxfer:    {stat([b[1] for b in button])}")
    print(f"  Blender side:       {stat([b[0] - b[1] for b in button])} (export, import, new action)")
    print(f"msxfer transfer alone on the exported file: {stat(cli)}")

if __name__ == "__main__":
    main()
