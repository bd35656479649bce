"""What ``msxfer skeleton`` reports about a file's skeleton: roles, unmapped joints, axes and size.

Whether a checkpoint can style the file is the pipeline's to say (``msxfer.skeleton_report``): the rig
layer never imports the pipeline."""
from __future__ import annotations

from .axes import axis_name, world_axes
from .fit import choose_reference, is_native
from .roles import RigError, find_roles


def describe(motion, ck_skeleton, joint_map: dict[str, str] | None = None, name: str = "file") -> dict:
    """A JSON-ready summary of ``motion``'s skeleton against a checkpoint's skeleton ``ck_skeleton``:
    roles, unmapped joints, up axis, height and units, which pose its frames are read in and whether
    it is the checkpoint's own (``native``). ``missing``: the roles the skeleton has no joint of its
    own for (``Roles.missing``: a head, neck, hands, toes, arms, clavicles), styled without them;
    ``stand_ins``: role -> the joint that takes a missing one's place (the top of the torso for a
    head by another name). A file whose roles cannot be found is ``humanoid`` False and cannot be
    styled, with the reason."""
    info = dict(file=name, joints=motion.skeleton.n_joints, frames=motion.n_frames, fps=round(motion.fps, 6))
    try:
        roles = find_roles(motion.skeleton, joint_map, name)
        _, _, axes, ref = choose_reference(motion, roles, name, check_upright=not joint_map)
    except RigError as e:
        return info | dict(humanoid=False, can_style=False, reason=" ".join(str(e).split()))
    native = joint_map is None and is_native(motion, ck_skeleton)
    up, _ = world_axes(motion, roles, axes)
    return info | dict(humanoid=True, roles=roles.named(), unmapped=roles.unmapped(), missing=roles.missing(),
                       stand_ins={r: motion.skeleton.names[j] for r, j in roles.stand_ins.items()}, up=axis_name(up),
                       height=round(axes.height, 4), units=axes.units(), reference=ref, native=native)
