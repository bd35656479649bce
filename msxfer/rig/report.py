"""What ``msxfer skeleton`` reports about a file: roles, unmapped joints, axes, size, and whether
a checkpoint can style it."""
from __future__ import annotations

from .axes import axis_name, world_axes
from .retarget import choose_reference, is_native
from .roles import RigError, find_roles


def describe(motion, ck, joint_map: dict[str, str] | None = None, name: str = "file") -> dict:
    """A JSON-ready summary of ``motion``'s skeleton against checkpoint ``ck``: roles, unmapped
    joints, up axis, height and units, and whether ``pipeline.prepare`` accepts it (with the
    checkpoint joints it would hold at their training values)."""
    from ..pipeline import TransferError, prepare

    info = dict(file=name, joints=motion.skeleton.n_joints, frames=motion.n_frames, fps=round(motion.fps, 6))
    try:
        roles = find_roles(motion.skeleton, joint_map, name)
        _, _, axes, ref = choose_reference(motion, roles, name, check_upright=not joint_map)
    except RigError as e:
        return info | dict(humanoid=False, can_style=False, reason=" ".join(str(e).split()))
    native = joint_map is None and is_native(motion, ck.skeleton)
    up, _ = world_axes(motion, roles, axes)
    info |= dict(humanoid=True, roles=roles.named(), unmapped=roles.unmapped(), up=axis_name(up),
                 height=round(axes.height, 4), units=axes.units(), reference=ref, native=native)
    try:
        held = [ck.skeleton.names[j] for j in prepare(motion, ck, name, joint_map).held]
    except (TransferError, RigError) as e:
        return info | dict(can_style=False, held=[], reason=" ".join(str(e).split()))
    how = "on the checkpoint's own skeleton" if native else "mapped onto the checkpoint's skeleton by role"
    return info | dict(can_style=True, held=held, reason=how)


def human(info: dict) -> str:
    """Lines for a terminal."""
    head = f"{info['file']}: {info['joints']} joints, {info['frames']} frames at {info['fps']:g} fps"
    if not info["humanoid"]:
        return f"{head}\n  cannot style: {info['reason']}"
    roles = ", ".join(f"{r}={j}" for r, j in info["roles"].items())
    unmapped = info["unmapped"]
    more = f" (+{len(unmapped) - 12} more)" if len(unmapped) > 12 else ""
    return "\n".join([head, f"  roles: {roles}",
                      f"  unmapped: {', '.join(unmapped[:12]) + more if unmapped else 'none'}",
                      f"  up {info['up']}, height {info['height']:g} "
                      f"({info['units']}), frames read in {_pose(info['reference'])}",
                      f"  held at training values: {', '.join(info['held']) or 'none'}",
                      f"  {'can' if info['can_style'] else 'cannot'} style: {info['reason']}"])


def _pose(reference: str) -> str:
    """``"rest pose"`` -> ``"the rest pose"``, ``"frame 12"`` -> ``"frame 12"``."""
    return reference if reference.startswith("frame ") else f"the {reference}"
