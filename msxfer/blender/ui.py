"""The add-on's Blender side: preferences, the scene's settings, the operators and the sidebar panel.

``msxfer.style_action`` styles the active armature's action: Blender's BVH exporter writes it to a
temporary folder, ``msxfer transfer`` styles it in a subprocess, Blender's BVH importer reads the
result back and ``bake`` writes it as a new action ``<action>.<style>`` on the same armature. The
original action is not changed; the temporary armature the importer makes is removed.
"""
# no ``from __future__ import annotations``: the properties' annotations must stay calls that
# Blender's register_class reads as they are
import math
import os
import tempfile
import time

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, PointerProperty, StringProperty

from . import bake, runner

_STYLES: dict[tuple[str, str], list[str]] = {}  # (executable, checkpoint) -> named styles, once looked up


def _preference(context) -> str:
    addon = context.preferences.addons.get(__package__)
    prefs = getattr(addon, "preferences", None)
    return bpy.path.abspath(prefs.executable) if prefs is not None and prefs.executable else ""


def _path(value: str) -> str:
    """A path as the user typed it, ``//`` (the blend file's folder) resolved."""
    return bpy.path.abspath(value) if value.strip() else ""


def _checkpoint(value: str) -> str:
    # a shipped name ("xia") stays a name; a path is resolved
    return _path(value) if os.sep in value or value.startswith("//") or value.endswith(".pt") else value.strip()


class MSXFER_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    executable: StringProperty(
        name="msxfer executable", subtype="FILE_PATH",
        description=f"The msxfer program; empty: ${runner.ENV_VAR}, then msxfer on the PATH")

    def draw(self, context):
        self.layout.prop(self, "executable")


def _search_styles(settings, context, edit_text):
    """Suggestions for the style name: the checkpoint's named styles, looked up once per checkpoint."""
    try:
        key = (runner.find_executable(_preference(context)), _checkpoint(settings.checkpoint))
    except runner.AddonError:
        return []
    if key not in _STYLES:
        try:
            _STYLES[key] = runner.list_styles(*key)
        except runner.AddonError:  # not asked again on every key press; the refresh button says why
            _STYLES[key] = []
    return [s for s in _STYLES[key] if edit_text.lower() in s.lower()]


class MSXFER_PG_settings(bpy.types.PropertyGroup):
    """The panel's choices, kept with the scene."""

    style_source: EnumProperty(name="Style from", items=(
        ("NAMED", "Named", "A named style of the checkpoint"),
        ("CLIP", "Clip", "The style of a BVH clip")))
    style_name: StringProperty(name="Style", search=_search_styles, search_options={"SUGGESTION"},
                               description="A named style of the checkpoint (msxfer styles)")
    style_clip: StringProperty(name="Clip", subtype="FILE_PATH", description="A .bvh clip in the wanted style")
    strength: FloatProperty(name="Strength", default=1.0, min=0.0, soft_max=1.5,
                            description="0 = the action unchanged, 1 = full style")
    foot_lock: BoolProperty(name="Foot lock", default=True,
                            description="Hold the feet while the action's feet are planted, so no sliding is added")
    checkpoint: StringProperty(name="Checkpoint", subtype="FILE_PATH", default="",
                               description="A checkpoint file or shipped name; empty: msxfer's default (xia-any-rig), "
                                           "which reads the motion from joint positions, whatever the rest pose and "
                                           "bone orientations")

    def style(self) -> str:
        return self.style_name.strip() if self.style_source == "NAMED" else _path(self.style_clip)


def _active_armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" else None


class MSXFER_OT_style_action(bpy.types.Operator):
    """Style the active armature's action with msxfer, as a new action on the same armature"""

    bl_idname = "msxfer.style_action"
    bl_label = "Style action"
    bl_options = {"REGISTER", "UNDO"}

    style: StringProperty(name="Style", description="A named style of the checkpoint, or the path of a .bvh clip")
    strength: FloatProperty(name="Strength", default=1.0, min=0.0, soft_max=1.5)
    foot_lock: BoolProperty(name="Foot lock", default=True)
    checkpoint: StringProperty(name="Checkpoint", default="",
                               description="A checkpoint file or shipped name; empty: msxfer's default (xia-any-rig)")

    @classmethod
    def poll(cls, context):
        obj = _active_armature(context)
        if obj is None:
            cls.poll_message_set("The active object is not an armature")
        elif obj.animation_data is None or obj.animation_data.action is None:
            cls.poll_message_set("The active armature has no action")
        else:
            return True
        return False

    def execute(self, context):
        obj = _active_armature(context)
        wm = context.window_manager
        start = time.perf_counter()
        wm.progress_begin(0, 100)
        try:
            with tempfile.TemporaryDirectory(prefix="msxfer-blender-") as tmp:
                new, warnings = self._style(context, obj, tmp, wm.progress_update)
        except (runner.AddonError, RuntimeError) as e:
            self.report({"ERROR"}, _one_line(e))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        for w in warnings:
            self.report({"WARNING"}, f"msxfer: {w}")
        self.report({"INFO"}, f"{new.name}: styled in {time.perf_counter() - start:.1f} s")
        return {"FINISHED"}

    def _style(self, context, obj, tmp: str, progress):
        """Export, style, import, write; returns the new action and msxfer's warnings."""
        action = obj.animation_data.action
        content, styled = os.path.join(tmp, "content.bvh"), os.path.join(tmp, "styled.bvh")
        style = _path(self.style) if runner.is_clip(self.style) else self.style
        cmd = runner.transfer_command(runner.find_executable(_preference(context)), content, styled, style,
                                      self.strength, self.foot_lock, _checkpoint(self.checkpoint))
        runner.check_bone_names([b.name for b in obj.data.bones])
        frames = bake.frame_range(action)
        with bake.preserved_scene(context):
            bake.export_bvh(context, obj, content, frames)
            progress(10)
            done = runner.run(cmd, tick=lambda s: progress(10 + 70 * (1 - math.exp(-s / 4))),
                              names={content: f'action "{action.name}"', styled: "the styled action"})
            progress(80)
            with bake.imported_bvh(context, styled) as imported:
                poses = bake.imported_poses(imported, frames[1] - frames[0] + 1)
                targets = bake.carried_poses(imported, obj, poses)
            progress(90)
            channels = bake.bone_channels(obj, targets)
            new, slot = bake.write_action(obj, runner.action_name(action.name, style), channels, frames[0], action)
            if action.users <= 1:  # the armature is its only user: keep it when the armature moves on
                action.use_fake_user = True
            bake.assign(obj, new, slot)
        progress(100)
        return new, runner.warning_lines(done.stderr)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text[len("Error:"):].strip() if text.startswith("Error:") else text


class MSXFER_OT_list_styles(bpy.types.Operator):
    """List the checkpoint's named styles (msxfer styles)"""

    bl_idname = "msxfer.list_styles"
    bl_label = "Refresh styles"

    def execute(self, context):
        settings = context.scene.msxfer
        try:
            key = (runner.find_executable(_preference(context)), _checkpoint(settings.checkpoint))
            _STYLES[key] = runner.list_styles(*key)
        except runner.AddonError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, "styles: " + ", ".join(_STYLES[key]))
        return {"FINISHED"}


class MSXFER_PT_panel(bpy.types.Panel):
    bl_idname = "MSXFER_PT_panel"
    bl_label = "Motion style"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "msxfer"

    def draw(self, context):
        layout, settings = self.layout, context.scene.msxfer
        obj = _active_armature(context)
        action = obj.animation_data.action if obj is not None and obj.animation_data is not None else None
        if obj is None:
            layout.label(text="Select an armature", icon="INFO")
        else:
            first, last = bake.frame_range(action) if action is not None else (0, -1)
            layout.label(text=f"{action.name}: frames {first}-{last}" if action else "No action", icon="ACTION")
        layout.prop(settings, "style_source", expand=True)
        if settings.style_source == "NAMED":
            row = layout.row(align=True)
            row.prop(settings, "style_name", text="")
            row.operator(MSXFER_OT_list_styles.bl_idname, text="", icon="FILE_REFRESH")
        else:
            layout.prop(settings, "style_clip", text="")
        layout.prop(settings, "strength", slider=True)
        layout.prop(settings, "foot_lock")
        layout.prop(settings, "checkpoint")
        op = layout.operator(MSXFER_OT_style_action.bl_idname, icon="ARMATURE_DATA")
        op.style, op.strength, op.foot_lock = settings.style(), settings.strength, settings.foot_lock
        op.checkpoint = settings.checkpoint


_CLASSES = (MSXFER_AP_preferences, MSXFER_PG_settings, MSXFER_OT_style_action, MSXFER_OT_list_styles, MSXFER_PT_panel)


def register() -> None:
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.msxfer = PointerProperty(type=MSXFER_PG_settings)


def unregister() -> None:
    del bpy.types.Scene.msxfer
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
    _STYLES.clear()
