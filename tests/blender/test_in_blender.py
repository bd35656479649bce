"""The add-on inside Blender (the bpy module, headless): ``msxfer.style_action`` on armatures
imported from BVH, FBX and glTF, strength 0 giving the poses back, errors that change nothing, and
``register``/``unregister`` leaving nothing behind. msxfer itself runs as a separate program."""
from __future__ import annotations

import math
import os
import random
import shutil
import sys
import types

from pathlib import Path

import pytest

from blender_needs import require_bpy

require_bpy()  # one skip for the module where bpy is absent (a failure in CI's Blender step)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# every kind of data the operator could leave behind; the new action is the only change
DATA = ("objects", "armatures", "actions", "meshes", "materials", "collections", "cameras", "lights", "images",
        "textures", "node_groups", "worlds", "scenes", "texts")


def _import_bvh(bpy, path):
    bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=True, update_scene_duration=True)
    return bpy.context.active_object


def _reimported(bpy, obj, tmp_path, route: str):
    """``obj`` exported to FBX (the Mixamo route) or glTF by Blender, the scene cleared, and the file
    imported again: an armature with the importer's own bone orientations."""
    fps = bpy.context.scene.render.fps
    path = tmp_path / f"{obj.name}.{route}"
    with bpy.context.temp_override(selected_objects=[obj], active_object=obj):
        if route == "fbx":
            bpy.ops.export_scene.fbx(filepath=str(path), use_selection=True, add_leaf_bones=False, bake_anim=True)
        else:
            bpy.ops.export_scene.gltf(filepath=str(path), use_selection=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.render.fps = fps
    if route == "fbx":
        bpy.ops.import_scene.fbx(filepath=str(path))
    else:
        bpy.ops.import_scene.gltf(filepath=str(path))
    (arm,) = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    bpy.context.view_layer.objects.active = arm
    return arm


def _fcurves(action):
    from bpy_extras import anim_utils

    (slot,) = action.slots
    return anim_utils.action_get_channelbag_for_slot(action, slot).fcurves


def _keys(action) -> dict:
    return {(fc.data_path, fc.array_index): tuple(tuple(k.co) for k in fc.keyframe_points) for fc in _fcurves(action)}


def _counts(bpy) -> dict:
    return {name: len(getattr(bpy.data, name)) for name in DATA}


def _state(bpy) -> dict:
    """What the operator must leave as it was, besides the data counts."""
    ctx, scene = bpy.context, bpy.context.scene
    return dict(active=ctx.view_layer.objects.active, selected={o.name for o in ctx.selected_objects},
                frame=scene.frame_current, fps=(scene.render.fps, scene.render.fps_base),
                range=(scene.frame_start, scene.frame_end), mode=ctx.mode)


def _poses(bpy, obj, action, step: int = 5) -> list[dict]:
    """Armature-space pose matrices of every bone on every ``step``-th frame of ``action``."""
    adt, scene = obj.animation_data, bpy.context.scene
    keep = adt.action, adt.action_slot, scene.frame_current
    adt.action = action
    adt.action_slot = action.slots[0]
    first, last = (int(round(f)) for f in action.frame_range)
    out = []
    for f in range(first, last + 1, step):
        scene.frame_set(f)
        out.append({pb.name: pb.matrix.copy() for pb in obj.pose.bones})
    adt.action, adt.action_slot = keep[:2]
    scene.frame_set(keep[2])
    return out


def _differences(a: list[dict], b: list[dict]) -> tuple[float, float]:
    """The largest head distance and the largest difference of a rotation-matrix element."""
    moved = max((p[n].translation - q[n].translation).length for p, q in zip(a, b) for n in p)
    turned = max(abs(x - y) for p, q in zip(a, b) for n in p
                 for rp, rq in zip(p[n].to_3x3().normalized(), q[n].to_3x3().normalized()) for x, y in zip(rp, rq))
    return moved, turned


def _height(poses: list[dict]) -> float:
    z = [m.translation.z for m in poses[0].values()]
    return max(z) - min(z)


def _style(bpy, obj, **props):
    """Run the operator on ``obj`` and check what it must always do: one new action, named
    ``<action>.<style>``, active on ``obj``, over the same frames and bones; the original action's
    keys, every other data-block and the selection, frame and mode untouched."""
    original = obj.animation_data.action
    keys, counts, state = _keys(original), _counts(bpy), _state(bpy)
    assert bpy.ops.msxfer.style_action(**props) == {"FINISHED"}
    new = obj.animation_data.action
    label = os.path.splitext(os.path.basename(props["style"]))[0]
    assert new != original and new.name == f"{original.name}.{label}"
    assert tuple(new.frame_range) == tuple(original.frame_range)
    assert _keys(original) == keys and original.users >= 1  # a fake user where the armature was its only one
    assert _counts(bpy) == dict(counts, actions=counts["actions"] + 1)
    assert _state(bpy) == state
    keyed = {fc.data_path.split('"')[1] for fc in _fcurves(new)}
    assert keyed == {b.name for b in obj.data.bones}
    return original, new


def test_a_bvh_import_gets_a_styled_action(scene, bpy):
    obj = _import_bvh(bpy, EXAMPLES / "walk.bvh")
    original, new = _style(bpy, obj, style="old")
    before, after = _poses(bpy, obj, original), _poses(bpy, obj, new)
    moved, turned = _differences(before, after)
    assert turned > 0.05, "the poses must change"
    assert moved < 0.5 * _height(before)


def test_a_style_clip_and_the_fbx_route(scene, bpy, tmp_path):
    """An armature that Blender wrote to FBX and read back (bone orientations of the FBX importer,
    quaternion rotations), styled by a BVH clip."""
    obj = _reimported(bpy, _import_bvh(bpy, EXAMPLES / "run.bvh"), tmp_path, "fbx")
    assert {pb.rotation_mode for pb in obj.pose.bones} == {"QUATERNION"}
    original, new = _style(bpy, obj, style=str(EXAMPLES / "walk.bvh"), strength=1.0, foot_lock=False)
    assert new.name.endswith(".walk")
    moved, turned = _differences(_poses(bpy, obj, original), _poses(bpy, obj, new))
    assert turned > 0.05


def _world_heads(bpy, obj, action, step: int = 5) -> list:
    """World positions of every bone's head on every ``step``-th frame of ``action``."""
    return [[obj.matrix_world @ m.translation for m in pose.values()] for pose in _poses(bpy, obj, action, step)]


def test_the_default_styles_an_action_alike_by_the_bvh_and_the_fbx_route(scene, bpy, tmp_path):
    """The FBX importer gives the armature another rest pose than the BVH importer (bones turned by
    up to 77 degrees) for the same action. The add-on's default checkpoint reads joint positions, so
    both come out styled alike: within 0.05 body heights, where the FBX round trip itself moves the
    content's joints by up to 0.006."""
    obj = _reimported(bpy, _import_bvh(bpy, EXAMPLES / "walk.bvh"), tmp_path, "fbx")
    _, new = _style(bpy, obj, style="old")
    by_fbx = _world_heads(bpy, obj, new)
    bpy.ops.wm.read_homefile(use_empty=True)  # FBX export bakes every action in the file: none styled yet
    obj = _import_bvh(bpy, EXAMPLES / "walk.bvh")
    _, new = _style(bpy, obj, style="old")
    by_bvh = _world_heads(bpy, obj, new)
    height = _height(_poses(bpy, obj, new))
    assert len(by_bvh) == len(by_fbx)
    apart = max((a - b).length for pa, pb in zip(by_bvh, by_fbx) for a, b in zip(pa, pb))
    assert apart < 0.05 * height, f"{apart / height:.3f} body heights apart"


def _rolled(bpy, obj, tmp_path):
    """Every bone's roll changed at random (other rest orientations, same heads), in pose mode."""
    rng = random.Random(0)
    bpy.ops.object.mode_set(mode="EDIT")
    for bone in obj.data.edit_bones:
        bone.roll = rng.uniform(-math.pi, math.pi)
    bpy.ops.object.mode_set(mode="POSE")
    return obj


def _from_frame_minus_10(bpy, obj, tmp_path):
    for fc in _fcurves(obj.animation_data.action):
        for k in fc.keyframe_points:
            for point in (k.co, k.handle_left, k.handle_right):
                point.x -= 11
    return obj


def _mixamo_like(bpy, obj, tmp_path):
    """Mixamo's bone names on an object scaled to centimetres and turned Y-up, as its FBX files come."""
    for bone in obj.data.bones:
        bone.name = f"mixamorig:{bone.name}"
    obj.scale, obj.rotation_euler = (0.01, 0.01, 0.01), (math.pi / 2, 0, 0)
    return obj


ROUTES = {"bvh": lambda bpy, obj, tmp: obj, "fbx": lambda bpy, obj, tmp: _reimported(bpy, obj, tmp, "fbx"),
          "gltf": lambda bpy, obj, tmp: _reimported(bpy, obj, tmp, "glb"), "rolled-in-pose-mode": _rolled,
          "from-frame-minus-10": _from_frame_minus_10, "mixamo-like": _mixamo_like}


@pytest.mark.parametrize("route", sorted(ROUTES))
def test_strength_0_gives_the_poses_back(scene, bpy, tmp_path, route):
    """To Blender's BVH round trip (6 decimals in the file, single-precision keys): 1e-5 of the
    body's height, 1e-5 in a rotation matrix."""
    obj = ROUTES[route](bpy, _import_bvh(bpy, EXAMPLES / "walk.bvh"), tmp_path)
    original, new = _style(bpy, obj, style="proud", strength=0.0)
    before = _poses(bpy, obj, original)
    moved, turned = _differences(before, _poses(bpy, obj, new))
    assert moved < 1e-5 * _height(before) and turned < 1e-5, (moved, turned)


def _chain(bpy):
    """A three-bone chain with a 60-frame action: no skeleton msxfer can map."""
    arm = bpy.data.armatures.new("chain")
    obj = bpy.data.objects.new("chain", arm)
    bpy.context.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i in range(3):
        bone = arm.edit_bones.new(f"bone{i}")
        bone.head, bone.tail, bone.parent = (0, 0, i), (0, 0, i + 1), parent
        parent = bone
    bpy.ops.object.mode_set(mode="OBJECT")
    for f in range(1, 61):
        for pb in obj.pose.bones:
            pb.rotation_mode = "XYZ"
            pb.rotation_euler = (math.sin(f / 10), 0, 0)
            pb.keyframe_insert("rotation_euler", frame=f)
    return obj


def _refused(bpy, obj, match: str, **props):
    """The operator fails with one reported line matching ``match`` and changes nothing."""
    action, keys, counts, state = obj.animation_data.action, _keys(obj.animation_data.action), _counts(bpy), _state(bpy)
    with pytest.raises(RuntimeError, match=match) as e:
        bpy.ops.msxfer.style_action(**props)
    assert str(e.value).strip().count("\n") == 0, str(e.value)
    assert obj.animation_data.action == action and _keys(action) == keys
    assert _counts(bpy) == counts and _state(bpy) == state
    return str(e.value)


def test_a_skeleton_msxfer_cannot_map_is_reported_and_changes_nothing(scene, bpy):
    line = _refused(bpy, _chain(bpy), r'^Error: msxfer: action "chainAction": not a humanoid skeleton', style="old")
    assert "msxfer-blender-" not in line  # the temporary file is named as the user knows it


def test_an_output_msxfer_refuses_is_reported_and_changes_nothing(scene, bpy):
    obj = _import_bvh(bpy, EXAMPLES / "run.bvh")
    _refused(bpy, obj, r'^Error: msxfer: action "run": the styled body is not plausible, nothing was written: ',
             style="strutting", strength=6.0)


def test_bone_names_with_spaces_are_refused_before_anything_runs(scene, bpy):
    obj = _import_bvh(bpy, EXAMPLES / "walk.bvh")
    obj.data.bones["LeftArm"].name = "Left Arm"
    _refused(bpy, obj, r"bone names with spaces cannot go through BVH: 'Left Arm'; rename them", style="old")


def test_a_missing_executable_is_reported_and_changes_nothing(scene, bpy, monkeypatch, tmp_path):
    obj = _import_bvh(bpy, EXAMPLES / "walk.bvh")
    monkeypatch.setenv("MSXFER_EXECUTABLE", str(tmp_path / "no-msxfer"))
    _refused(bpy, obj, r"msxfer executable not found: .*no-msxfer \(set by MSXFER_EXECUTABLE\)", style="old")
    monkeypatch.delenv("MSXFER_EXECUTABLE")
    monkeypatch.setenv("PATH", str(tmp_path))
    _refused(bpy, obj, r"msxfer executable not found: set it in the add-on preferences or MSXFER_EXECUTABLE, "
             r"or put msxfer on the PATH", style="old")


def test_an_unknown_style_and_a_missing_clip_are_reported(scene, bpy, tmp_path):
    obj = _import_bvh(bpy, EXAMPLES / "walk.bvh")
    _refused(bpy, obj, r"^Error: msxfer: .*no-such-style", style="no-such-style")
    _refused(bpy, obj, r"gone\.bvh: style clip not found", style=str(tmp_path / "gone.bvh"))
    _refused(bpy, obj, r"choose a style", style=" ")


def test_the_add_on_preference_comes_first(scene, bpy, addon, monkeypatch, tmp_path):
    prefs = bpy.context.preferences.addons[addon].preferences
    prefs.executable = str(tmp_path / "preferred-msxfer")
    try:
        _refused(bpy, _import_bvh(bpy, EXAMPLES / "walk.bvh"), r"preferred-msxfer \(set by the add-on preference\)",
                 style="old")
    finally:
        prefs.executable = ""


class _Layout:
    """Records what a panel draws (headless Blender has no UI to draw into)."""

    def __init__(self, log):
        self.log = log

    def row(self, **kw):
        return self

    def label(self, text="", **kw):
        self.log.append(("label", text))

    def prop(self, data, name, **kw):
        self.log.append(("prop", name))

    def operator(self, idname, **kw):
        self.log.append(("operator", idname))
        props = types.SimpleNamespace()
        self.log.append(("properties", props))
        return props


def _draw(bpy):
    log = []
    bpy.types.MSXFER_PT_panel.draw(types.SimpleNamespace(layout=_Layout(log)), bpy.context)
    return log


def test_the_panel_and_its_settings(scene, bpy, addon):
    panel = bpy.types.MSXFER_PT_panel
    assert (panel.bl_space_type, panel.bl_region_type, panel.bl_category) == ("VIEW_3D", "UI", "msxfer")
    settings = scene.msxfer
    assert (settings.strength, settings.foot_lock, settings.checkpoint, settings.style_source) == (
        1.0, True, "", "NAMED")
    assert ("label", "Select an armature") in _draw(bpy)
    obj = _import_bvh(bpy, EXAMPLES / "walk.bvh")
    settings.style_name, settings.strength = "old", 0.5
    log = _draw(bpy)
    assert ("label", "walk: frames 1-480") in log and ("prop", "style_name") in log
    assert ("operator", "msxfer.style_action") in log and ("operator", "msxfer.list_styles") in log
    props = dict(log)["properties"]
    assert (props.style, props.strength, props.foot_lock, props.checkpoint) == ("old", 0.5, True, "")
    settings.style_source, settings.style_clip = "CLIP", str(EXAMPLES / "run.bvh")
    assert ("prop", "style_clip") in _draw(bpy) and dict(_draw(bpy))["properties"].style == str(EXAMPLES / "run.bvh")
    # the style name's suggestions: msxfer styles --json, looked up once
    search = sys.modules[f"{addon}.ui"]._search_styles
    assert "old" in search(settings, bpy.context, "") and search(settings, bpy.context, "OL") == ["old"]
    assert bpy.ops.msxfer.list_styles() == {"FINISHED"}
    assert obj.animation_data.action.name == "walk"


def test_unregister_leaves_nothing_behind(scene, bpy, addon):
    bpy.ops.preferences.addon_disable(module=addon)
    try:
        assert not hasattr(bpy.types, "MSXFER_PT_panel") and not hasattr(bpy.types, "MSXFER_OT_style_action")
        assert not hasattr(bpy.types.Scene, "msxfer")
        with pytest.raises((AttributeError, RuntimeError)):
            bpy.ops.msxfer.style_action(style="old")
    finally:
        bpy.ops.preferences.addon_enable(module=addon)
    assert hasattr(bpy.types, "MSXFER_PT_panel")


def test_the_zip_also_installs_as_a_legacy_add_on(scene, bpy, addon, addon_zip):
    """Blender's "Install legacy Add-on" reads the zip's ``bl_info`` instead of its manifest."""
    import addon_utils

    bpy.ops.preferences.addon_disable(module=addon)
    folder = Path(bpy.utils.user_resource("SCRIPTS", path="addons")) / "msxfer_blender"
    try:
        assert bpy.ops.preferences.addon_install(filepath=str(addon_zip)) == {"FINISHED"}
        assert bpy.ops.preferences.addon_enable(module="msxfer_blender") == {"FINISHED"}
        assert hasattr(bpy.types, "MSXFER_PT_panel")
        assert addon_utils.module_bl_info(sys.modules["msxfer_blender"])["category"] == "Animation"
        bpy.ops.preferences.addon_disable(module="msxfer_blender")
        assert not hasattr(bpy.types, "MSXFER_PT_panel")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        addon_utils.modules_refresh()
        bpy.ops.preferences.addon_enable(module=addon)
    assert hasattr(bpy.types, "MSXFER_PT_panel")
