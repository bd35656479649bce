"""msxfer's Blender add-on: a sidebar tab "msxfer" in the 3D view that styles the active armature's
action with msxfer, run as a separate program, and writes the result as a new action.

This package is the add-on itself (``msxfer blender-addon`` zips it as ``msxfer_blender``); it
imports neither torch nor msxfer, and ``bpy`` only in ``register``. ``runner`` is its Blender-free
half (the executable, command lines, report lines), ``bake`` the motion's way out and back,
``ui`` the operators and panel; ``package`` writes the zip and is not part of it.
"""

bl_info = {
    "name": "msxfer: motion style transfer",
    "author": "msxfer developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "3D Viewport > Sidebar > msxfer",
    "description": "Style the active armature's action with msxfer (a named style or a BVH style clip)",
    "category": "Animation",
}


def register() -> None:
    from . import ui

    ui.register()


def unregister() -> None:
    from . import ui

    ui.unregister()
