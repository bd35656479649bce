"""The add-on's motion half: an armature's action out to BVH with Blender's exporter, and a BVH
result back in with Blender's importer as a new action on the same armature.

How the result gets onto the armature. Blender's BVH exporter writes each bone's pose relative to
its rest, in armature space (the BVH's rest pose is the armature's rest pose with every joint
frame aligned to the armature's axes), and its importer builds a new armature whose bones have the
same heads but rest orientations (rolls, directions) of its own. So the imported bone j's
armature-space pose matrix ``P_j`` and the original's ``Q_j`` carry the same joint motion,
``G_j = P_j R_j^-1 = Q_j S_j^-1`` for the two rest matrices ``R_j`` (imported) and ``S_j``
(original), that is ``Q_j = P_j R_j^-1 S_j``. That holds whatever rest orientations the original had
(BVH, FBX or glTF imports), and whatever its bones' inheritance options, since each ``Q_j`` is turned
back into the bone's own channels by ``Bone.convert_local_to_pose``. The imported armature's poses
are read from its keyframes (one per frame) rather than by stepping the scene, so no other object of
the scene is evaluated on the way in; the temporary armature is removed afterwards.
"""
from __future__ import annotations

from contextlib import contextmanager

import bpy
from mathutils import Euler, Matrix, Quaternion

# the imported armature's space must be the original's: no axis change, no scale
_IMPORT = dict(axis_forward="Y", axis_up="Z", global_scale=1.0, rotate_mode="QUATERNION", use_fps_scale=False,
               update_scene_fps=False, update_scene_duration=False, use_cyclic=False, frame_start=1)


def frame_range(action) -> tuple[int, int]:
    """The action's frame range as whole frames (first, last)."""
    start, end = action.frame_range
    return int(round(start)), max(int(round(end)), int(round(start)))


@contextmanager
def preserved_scene(context):
    """Restore the selection, the active object, the current frame and the active object's mode
    when the block ends, however it ends: the exporter and importer change them."""
    view_layer, scene = context.view_layer, context.scene
    active = view_layer.objects.active
    mode = active.mode if active is not None else "OBJECT"
    selected = [o for o in view_layer.objects if o.select_get()]
    frame = scene.frame_current, scene.frame_subframe
    if mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    try:
        yield
    finally:
        # the importer deselects every object and selects its own, which is gone by now (and the
        # view layer's list may still hold it until the next update: it is not walked here)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active
        if mode != "OBJECT" and active is not None:
            bpy.ops.object.mode_set(mode=mode)
        if (scene.frame_current, scene.frame_subframe) != frame:
            scene.frame_set(frame[0], subframe=frame[1])


def export_bvh(context, obj, path: str, frames: tuple[int, int]) -> None:
    """Write ``obj``'s evaluated pose over ``frames`` to ``path`` with Blender's BVH exporter (the
    scene's frame rate, armature space, every disconnected bone with its position channels)."""
    with context.temp_override(object=obj, active_object=obj):
        bpy.ops.export_anim.bvh(filepath=path, check_existing=False, frame_start=frames[0], frame_end=frames[1],
                                global_scale=1.0, rotate_mode="NATIVE", root_transform_only=False)


@contextmanager
def imported_bvh(context, path: str):
    """Import ``path`` with Blender's BVH importer; yield the temporary armature object, and remove
    it, its armature and its action when the block ends."""
    before = set(bpy.data.objects)
    try:
        bpy.ops.import_anim.bvh(filepath=path, **_IMPORT)
        new = [o for o in bpy.data.objects if o not in before]
        if len(new) != 1 or new[0].type != "ARMATURE":
            raise RuntimeError("Blender's BVH importer made no armature of msxfer's result")
        yield new[0]
    finally:  # whatever the importer made, even if it failed half-way
        for obj in [o for o in bpy.data.objects if o not in before]:
            data, adt = obj.data, obj.animation_data
            action = adt.action if adt is not None else None
            bpy.data.objects.remove(obj)
            if isinstance(data, bpy.types.Armature) and data.users == 0:
                bpy.data.armatures.remove(data)
            if action is not None and action.users == 0:
                bpy.data.actions.remove(action)


def _fcurves(action, obj):
    """The F-curves of ``obj``'s slot in ``action`` (Blender 4.4+ layered actions), or the
    action's own (4.2, 4.3)."""
    if hasattr(action, "slots"):
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, obj.animation_data.action_slot)
        return bag.fcurves if bag is not None else []
    return action.fcurves


def _keyed_values(fcurves, n: int) -> dict[tuple[str, int], list[float]]:
    """(data path, index) -> the ``n`` key values, one per frame, of the importer's F-curves."""
    values = {}
    for fc in fcurves:
        co = [0.0] * (2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", co)
        if len(co) != 2 * n:
            raise RuntimeError(f"imported BVH: {fc.data_path} has {len(co) // 2} keys, expected {n}")
        values[fc.data_path, fc.array_index] = co[1::2]
    return values


def _parents_first(bones) -> list:
    return sorted(bones, key=lambda b: len(b.parent_recursive))


def imported_poses(obj, n: int) -> dict[str, list[Matrix]]:
    """Bone name -> its armature-space pose matrix on each of the ``n`` frames of the importer's
    armature ``obj``, computed from its keyframes (location and quaternion channels)."""
    keys = _keyed_values(_fcurves(obj.animation_data.action, obj), n)
    poses: dict[str, list[Matrix]] = {}
    for bone in _parents_first(obj.data.bones):
        path = f'pose.bones["{bpy.utils.escape_identifier(bone.name)}"]'
        loc = [keys.get((f"{path}.location", i)) for i in range(3)]
        rot = [keys.get((f"{path}.rotation_quaternion", i)) for i in range(4)]
        parent = bone.parent
        mats = []
        for f in range(n):
            basis = Quaternion([r[f] for r in rot]).to_matrix().to_4x4() if rot[0] else Matrix.Identity(4)
            if loc[0]:
                basis.translation = [v[f] for v in loc]
            if parent is None:
                mats.append(bone.convert_local_to_pose(basis, bone.matrix_local))
            else:
                mats.append(bone.convert_local_to_pose(basis, bone.matrix_local, parent_matrix=poses[parent.name][f],
                                                       parent_matrix_local=parent.matrix_local))
        poses[bone.name] = mats
    return poses


def carried_poses(imported, obj, poses: dict[str, list[Matrix]]) -> dict[str, list[Matrix]]:
    """The same motion as ``poses`` (of the armature ``imported``) as pose matrices of ``obj``'s own
    bones: ``Q_j = P_j R_j^-1 S_j`` (the module's docstring)."""
    missing = [b.name for b in obj.data.bones if b.name not in poses]
    if missing:
        raise RuntimeError(f"msxfer's result lacks the bones {', '.join(missing[:5])}"
                           + (f" and {len(missing) - 5} more" if len(missing) > 5 else ""))
    out = {}
    for bone in obj.data.bones:
        fix = imported.data.bones[bone.name].matrix_local.inverted() @ bone.matrix_local
        out[bone.name] = [p @ fix for p in poses[bone.name]]
    return out


def _channels(pose_bone, basis: Matrix, previous):
    """(data path suffix, values) of one bone's channels for one frame: location (unless the bone
    is connected), then its rotation in its own rotation mode, continuous with ``previous``."""
    loc, quat, _scale = basis.decompose()
    mode = pose_bone.rotation_mode
    if mode == "QUATERNION":
        if previous is not None and quat.dot(Quaternion(previous)) < 0:
            quat.negate()
        rot = ("rotation_quaternion", tuple(quat))
    elif mode == "AXIS_ANGLE":
        axis, angle = quat.to_axis_angle()
        rot = ("rotation_axis_angle", (angle, *axis))
    else:
        euler = quat.to_euler(mode, Euler(previous, mode)) if previous is not None else quat.to_euler(mode)
        rot = ("rotation_euler", tuple(euler))
    if pose_bone.bone.use_connect and pose_bone.parent is not None:
        return [rot]
    return [("location", tuple(loc)), rot]


def bone_channels(obj, targets: dict[str, list[Matrix]]) -> dict[tuple[str, str], list[tuple[float, ...]]]:
    """(bone name, channel) -> per-frame values of ``obj``'s bone channels that give the armature-space
    pose matrices ``targets`` (``Bone.convert_local_to_pose`` honours each bone's inheritance
    options)."""
    out: dict[tuple[str, str], list[tuple[float, ...]]] = {}
    for pb in obj.pose.bones:
        bone, parent = pb.bone, pb.bone.parent
        previous = None
        for f, target in enumerate(targets[bone.name]):
            if parent is None:
                basis = bone.convert_local_to_pose(target, bone.matrix_local, invert=True)
            else:
                basis = bone.convert_local_to_pose(target, bone.matrix_local, parent_matrix=targets[parent.name][f],
                                                   parent_matrix_local=parent.matrix_local, invert=True)
            for channel, values in _channels(pb, basis, previous):
                out.setdefault((bone.name, channel), []).append(values)
                if channel != "location":
                    previous = values if pb.rotation_mode != "AXIS_ANGLE" else None
    return out


def _new_fcurve(action, slot, data_path: str, index: int, group: str):
    if slot is not None:
        from bpy_extras import anim_utils

        bag = anim_utils.action_ensure_channelbag_for_slot(action, slot)
        return bag.fcurves.new(data_path, index=index, group_name=group)
    return action.fcurves.new(data_path, index=index, action_group=group)


def write_action(obj, name: str, channels, first_frame: int, like):
    """A new action ``name`` for ``obj`` holding ``channels`` (bone channel values per frame from
    ``first_frame``), linear between keys, with the frame-range settings of the action ``like``."""
    linear = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    action = bpy.data.actions.new(name)
    try:
        slot = action.slots.new(id_type="OBJECT", name=obj.name) if hasattr(action, "slots") else None
        for (bone, channel), frames in channels.items():
            path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{channel}'
            for i in range(len(frames[0])):
                fc = _new_fcurve(action, slot, path, i, bone)
                fc.keyframe_points.add(len(frames))
                co = [v for f, values in enumerate(frames) for v in (first_frame + f, values[i])]
                fc.keyframe_points.foreach_set("co", co)
                fc.keyframe_points.foreach_set("interpolation", [linear] * len(frames))
                fc.update()
        if like.use_frame_range:
            action.use_frame_range = True
            action.frame_start, action.frame_end = like.frame_start, like.frame_end
        action.use_cyclic = like.use_cyclic
    except BaseException:
        bpy.data.actions.remove(action)
        raise
    return action, slot


def assign(obj, action, slot) -> None:
    """Make ``action`` (and its ``slot``) ``obj``'s active action."""
    adt = obj.animation_data or obj.animation_data_create()
    adt.action = action
    if slot is not None:
        adt.action_slot = slot
