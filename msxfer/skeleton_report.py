"""``msxfer skeleton``: what msxfer reads in each file's skeleton (``rig.report``) and whether a
checkpoint can style it (``pipeline.prepare`` accepts it), with the joints it would hold."""
from __future__ import annotations

from .bvh import BvhError, read_bvh
from .checkpoint import load_checkpoint
from .pipeline import POSITIONS_HINT, TransferError, held_joints, prepare
from .rig import RigError, load_joint_map
from .rig.report import describe as describe_skeleton


def describe(motion, ck, joint_map: dict[str, str] | None = None, name: str = "file") -> dict:
    """``rig.report.describe`` of ``motion`` against checkpoint ``ck``, and whether ``pipeline.prepare``
    accepts it (``can_style``, ``reason``), with the checkpoint joints it would hold at their training
    values (``held``)."""
    info = describe_skeleton(motion, ck.skeleton, joint_map, name)
    if not info["humanoid"]:
        return info
    if ck.motion_frames is not None:  # every chain is read from the motion; the rest pose gives only the axes
        info["reference"] = "motion"
    try:
        item = prepare(motion, ck, name, joint_map)
    except (TransferError, RigError) as e:
        return info | dict(can_style=False, held=[], reason=" ".join(str(e).split()))
    held = held_joints(item, ck)
    if item.rig is not None and item.rig.overruled:  # the geometry moved a role the names gave
        info |= dict(roles=item.rig.roles.named(), unmapped=item.rig.roles.unmapped(),
                     overruled={r: {"name": a, "geometry": b} for r, (a, b) in item.rig.overruled.items()})
    how = "on the checkpoint's own skeleton" if info["native"] else "mapped onto the checkpoint's skeleton by role"
    hint = dict(hint=POSITIONS_HINT) if held and ck.motion_frames is None else {}
    return info | dict(can_style=True, held=held, reason=how) | hint


def describe_files(paths: list[str], checkpoint=None, joint_map_path=None) -> list[dict]:
    """``describe`` of each BVH file of ``paths`` against a checkpoint (default: the shipped one). Of
    several files, one that cannot be read is reported as such and the others still are; a single
    one raises its error."""
    ck = load_checkpoint(checkpoint)
    joint_map = load_joint_map(joint_map_path) if joint_map_path else None
    return [_describe_path(p, ck, joint_map, alone=len(paths) == 1) for p in paths]


def _describe_path(path: str, ck, joint_map: dict[str, str] | None, alone: bool) -> dict:
    try:
        motion = read_bvh(path)
    except (BvhError, OSError) as e:
        if alone:
            raise
        return dict(file=path, humanoid=False, can_style=False, reason=" ".join(str(e).split()))
    return describe(motion, ck, joint_map, path)


def human(info: dict) -> str:
    """Lines for a terminal."""
    if "joints" not in info:  # not readable
        return f"{info['file']}\n  cannot style: {info['reason']}"
    head = f"{info['file']}: {info['joints']} joints, {info['frames']} frames at {info['fps']:g} fps"
    if not info["humanoid"]:
        return f"{head}\n  cannot style: {info['reason']}"
    roles = ", ".join(f"{r}={j}" for r, j in info["roles"].items())
    unmapped = info["unmapped"]
    more = f" (+{len(unmapped) - 12} more)" if len(unmapped) > 12 else ""
    overruled = "".join(f"\n  overruled by the geometry: {r} is {o['geometry']}, not {o['name']}"
                        for r, o in info.get("overruled", {}).items())
    stand_ins = ", ".join(f"{j} for the {r.replace('_', ' ')}" for r, j in info.get("stand_ins", {}).items())
    missing = ", ".join(r.replace("_", " ") for r in info.get("missing", []))
    overruled += f"\n  missing: {missing} (styled without)" if missing else ""
    overruled += f"\n  standing in: {stand_ins}" if stand_ins else ""
    return "\n".join([head, f"  roles: {roles}{overruled}",
                      f"  unmapped: {', '.join(unmapped[:12]) + more if unmapped else 'none'}",
                      f"  up {info['up']}, height {info['height']:g} "
                      f"({info['units']}), frames read in {_pose(info['reference'])}",
                      f"  held at training values: {', '.join(info['held']) or 'none'}",
                      f"  {'can' if info['can_style'] else 'cannot'} style: {info['reason']}"]
                     + ([f"  joints held: {info['hint']}"] if info.get("hint") else []))


def _pose(reference: str) -> str:
    """``"rest pose"`` -> ``"the rest pose"``, ``"frame 12"`` -> ``"frame 12"``, ``"motion"`` ->
    ``"the motion (joint positions)"``."""
    if reference == "motion":
        return "the motion (joint positions)"
    return reference if reference.startswith("frame ") else f"the {reference}"
