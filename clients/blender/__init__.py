"""MotionS for Blender: stylize an armature's action with a style prompt.

``bpy.ops.motions.stylize`` reads the armature and one of its actions, runs the torch-free
runtime (``motions_runtime.stylize``: the trained bundle that fits the skeleton, else the
matching engine) and adds the new clips as actions on the same armature, named as the CLI
names its animations (``stylized_<prompt>_<i>``). ``bpy.ops.motions.install_dependencies``
installs the runtime's packages into the add-on's ``vendor`` folder. See docs/blender.md.
"""

bl_info = {
    "name": "MotionS: stylize animation",
    "author": "motions",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D Viewport > Sidebar > MotionS; F3 > MotionS: Stylize Action",
    "description": "Stylize an armature's action from a text or motion prompt (torch-free MotionS runtime)",
    "category": "Animation",
}


def register() -> None:
    """Register the preferences, operators and panel (``bpy`` is imported here only, so
    that the package's numpy modules import without Blender)."""
    from . import ops

    ops.register()


def unregister() -> None:
    from . import ops

    ops.unregister()
