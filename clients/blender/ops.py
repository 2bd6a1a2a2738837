"""The add-on's Blender side: preferences, ``bpy.ops.motions.stylize``,
``bpy.ops.motions.install_dependencies`` and a sidebar panel (reads and writes Blender
data; the work is ``bridge.stylize_armature``)."""

from __future__ import annotations

import logging

import bpy

from . import deps  # numpy and the runtime are imported after deps.activate, in the functions

log = logging.getLogger(__name__)
ADDON = __package__


def _prefs():
    return bpy.context.preferences.addons[ADDON].preferences


def _activate() -> None:
    """The runtime on ``sys.path`` (``deps.activate`` with the preferences' folders);
    ``DependencyError`` naming what is missing and how to get it."""
    p = _prefs()
    deps.activate(p.site_packages, p.checkout)
    gone = deps.missing()
    if gone:
        raise deps.DependencyError(f"missing {', '.join(gone)}: Edit > Preferences > Add-ons > MotionS: 'Install "
                                   f"dependencies', or set 'Site-packages' / 'motions checkout'")


class MotionsPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    site_packages: bpy.props.StringProperty(
        name="Site-packages", subtype="DIR_PATH",
        description="A Python 3.11 site-packages folder that has numpy, onnxruntime, pygltflib and tokenizers "
                    "(offline use; searched after the add-on's vendor folder)")
    checkout: bpy.props.StringProperty(
        name="motions checkout", subtype="DIR_PATH",
        description="A motions source checkout whose runtime/ (and models/bundles) to use when no motions "
                    "package is installed")
    wheels: bpy.props.StringProperty(
        name="Wheel folder", subtype="DIR_PATH",
        description="Install dependencies offline from this folder of .whl files (pip --no-index --find-links)")

    def draw(self, context) -> None:
        col = self.layout.column()
        col.prop(self, "site_packages")
        col.prop(self, "checkout")
        col.prop(self, "wheels")
        col.operator("motions.install_dependencies", icon="IMPORT")
        col.label(text=f"vendor folder: {deps.vendor_dir()}")


class MOTIONS_OT_install_dependencies(bpy.types.Operator):
    """Install numpy, onnxruntime, pygltflib and tokenizers into the add-on's vendor folder
    with Blender's Python (pip; offline from the wheel folder)"""

    bl_idname = "motions.install_dependencies"
    bl_label = "Install dependencies"

    def execute(self, context):
        try:
            target = deps.install(wheels=_prefs().wheels)
        except deps.DependencyError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"installed into {target}")
        return {"FINISHED"}


def _armature_rest(obj):
    import numpy as np

    from .convert import ArmatureRest

    bones = obj.data.bones
    return ArmatureRest(tuple(b.name for b in bones), tuple(b.parent.name if b.parent else None for b in bones),
                        np.array([np.array(b.matrix_local) for b in bones]), np.array(obj.matrix_world))


def _sample_action(context, obj, action) -> tuple[np.ndarray, float, float]:
    """The action's pose per whole frame of its range: (F, J, 4, 4) ``PoseBone.matrix``,
    the scene's fps and the first frame. The armature's action and the scene's frame are
    restored."""
    import numpy as np

    scene = context.scene
    fps = scene.render.fps / scene.render.fps_base
    start, end = (int(np.floor(action.frame_range[0])), int(np.ceil(action.frame_range[1])))
    anim = obj.animation_data or obj.animation_data_create()
    before, frame = anim.action, (scene.frame_current, scene.frame_subframe)
    out = []
    try:
        anim.action = action
        for f in range(start, max(end, start + 1) + 1):
            scene.frame_set(f)
            out.append([np.array(pb.matrix) for pb in (obj.pose.bones[b.name] for b in obj.data.bones)])
    finally:
        anim.action = before
        scene.frame_set(frame[0], subframe=frame[1])
    return np.array(out), fps, float(start)


def _write_action(obj, clip, start: float, scene_fps: float):
    """A new action of ``clip`` (``bridge.Clip``): linear quaternion keys on every bone,
    location keys on the moving ones, key ``i`` at frame ``start + i * scene_fps / fps``."""
    import numpy as np

    act = bpy.data.actions.new(clip.name)
    act.use_fake_user = True
    n = clip.rotation.shape[0]
    frames = start + np.arange(n) * (scene_fps / clip.fps)
    for j, bone in enumerate(obj.data.bones):
        pb = obj.pose.bones[bone.name]
        pb.rotation_mode = "QUATERNION"
        chans = [("rotation_quaternion", clip.rotation[:, j])]
        if j in clip.translated:
            chans.append(("location", clip.location[:, j]))
        for prop, values in chans:
            for k in range(values.shape[1]):
                fc = act.fcurves.new(f'pose.bones["{bpy.utils.escape_identifier(bone.name)}"].{prop}', index=k,
                                     action_group=bone.name)
                fc.keyframe_points.add(n)
                fc.keyframe_points.foreach_set("co", np.column_stack([frames, values[:, k]]).ravel().astype(np.float32))
                fc.keyframe_points.foreach_set("interpolation", [bpy.types.Keyframe.bl_rna.properties[
                    "interpolation"].enum_items["LINEAR"].value] * n)
                fc.update()
    return act


class MOTIONS_OT_stylize(bpy.types.Operator):
    """Stylize the armature's action with a style prompt: new actions on the same armature"""

    bl_idname = "motions.stylize"
    bl_label = "MotionS: Stylize Action"
    bl_options = {"REGISTER", "UNDO"}

    armature: bpy.props.StringProperty(name="Armature", description="Armature object (default: the active one)")
    action: bpy.props.StringProperty(name="Action", description="Action to stylize (default: the armature's)")
    prompt: bpy.props.StringProperty(name="Prompt", default="old man", description="Style prompt (text)")
    motion_path: bpy.props.StringProperty(name="Motion prompt", subtype="FILE_PATH",
                                          description="A motion file as the prompt (BVH, glTF, ...); overrides the text")
    variations: bpy.props.IntProperty(name="Variations", default=1, min=1, max=16)
    seconds: bpy.props.FloatProperty(name="Length (s)", default=0.0, min=0.0, max=600.0,
                                     description="Clip length in seconds; 0: twice the bundle's training clip")
    alpha: bpy.props.FloatProperty(name="Alpha", default=1.0, min=0.0, max=1.0,
                                   description="0 = the content branch, 1 = fully stylized")
    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    engine: bpy.props.EnumProperty(name="Engine", default="auto", items=[
        ("auto", "Auto", "The trained bundle that fits the skeleton, else matching"),
        ("diffusion", "Diffusion", "A trained bundle only"),
        ("matching", "Matching", "Training-free patch matching of the action")])
    bundle: bpy.props.StringProperty(name="Bundle", subtype="DIR_PATH", description="Bundle folder (default: found "
                                     "from the armature's skeleton)")
    in_place: bpy.props.BoolProperty(name="In place", default=False, description="No horizontal root motion")
    noise_path: bpy.props.StringProperty(name="Initial noise", subtype="FILE_PATH", options={"HIDDEN"},
                                         description="x_T .npy (variations, frames, features), e.g. the CLI's --noise-out")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        obj = bpy.data.objects.get(self.armature) if self.armature else context.active_object
        if obj is None or obj.type != "ARMATURE":
            self.report({"ERROR"}, f"{self.armature or 'the active object'}: not an armature")
            return {"CANCELLED"}
        act = bpy.data.actions.get(self.action) if self.action else (
            obj.animation_data.action if obj.animation_data else None)
        if act is None:
            self.report({"ERROR"}, f"{obj.name}: no action {self.action!r}" if self.action else
                        f"{obj.name}: has no action; pick one")
            return {"CANCELLED"}
        try:
            _activate()
            import numpy as np
            from motions_runtime.errors import MotionsError

            from . import bridge
        except (deps.DependencyError, ImportError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        try:
            noise = np.load(bpy.path.abspath(self.noise_path), allow_pickle=False) if self.noise_path else None
            pose, fps, start = _sample_action(context, obj, act)
            res = bridge.stylize_armature(
                _armature_rest(obj), pose, fps, bridge.prompt_of(self.prompt, bpy.path.abspath(self.motion_path)
                                                                 if self.motion_path else ""),
                clip_name=act.name, character_name=obj.name, bundle_dir=bpy.path.abspath(self.bundle) or None,
                engine=self.engine, variations=self.variations if noise is None else int(noise.shape[0]),
                seconds=self.seconds or None if noise is None else None,
                frames=None if noise is None else int(noise.shape[1]), seed=self.seed, alpha=self.alpha,
                in_place=self.in_place, noise=noise)
        except (MotionsError, OSError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        made = [_write_action(obj, c, start, fps) for c in res.clips]
        obj.animation_data.action = made[0]
        self.report({"INFO"}, f"{res.engine}; new actions: {', '.join(a.name for a in made)}")
        return {"FINISHED"}


class MOTIONS_PT_panel(bpy.types.Panel):
    bl_label = "MotionS"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "MotionS"

    def draw(self, context) -> None:
        obj = context.active_object
        col = self.layout.column()
        if obj is None or obj.type != "ARMATURE":
            col.label(text="Select an armature")
            return
        act = obj.animation_data.action if obj.animation_data else None
        col.label(text=f"Action: {act.name if act else '(none)'}")
        col.operator("motions.stylize", icon="ARMATURE_DATA")


CLASSES = (MotionsPreferences, MOTIONS_OT_install_dependencies, MOTIONS_OT_stylize, MOTIONS_PT_panel)


def _menu(self, context) -> None:
    self.layout.operator(MOTIONS_OT_stylize.bl_idname)


def register() -> None:
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.VIEW3D_MT_object.append(_menu)


def unregister() -> None:
    bpy.types.VIEW3D_MT_object.remove(_menu)
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
