"""Operators: thin, each gathers its options and calls one plain function."""

import json

import bpy

from .props import denoise_options

_OPTION_NAMES = (
    "model",
    "strength",
    "frame_range",
    "frame_start",
    "frame_end",
    "only_selected",
    "fill_gaps",
    "enforce_bone_lengths",
    "keep_original",
    "joint_map",
)


def _preferences(context):
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


def _any_armature_poll(cls, context) -> bool:
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        cls.poll_message_set("Select an armature")
        return False
    return True


def _armature_poll(cls, context) -> bool:
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        cls.poll_message_set("Select an armature with an action")
        return False
    if obj.animation_data is None or obj.animation_data.action is None:
        cls.poll_message_set(f"Armature {obj.name!r} has no action")
        return False
    return True


@denoise_options
class ANIM_OT_eld_denoise(bpy.types.Operator):
    """Remove jitter and fill gaps in the active armature's action with the ELD denoiser"""

    bl_idname = "anim.eld_denoise"
    bl_label = "Denoise Selected Action"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context)

    def invoke(self, context, event):
        settings = context.scene.eld_settings
        for name in _OPTION_NAMES:
            if not self.properties.is_property_set(name):
                setattr(self, name, getattr(settings, name))
        return self.execute(context)

    def execute(self, context):
        from .denoise import DenoiseError, denoise_armature, summary_line

        prefs = _preferences(context)
        wm = context.window_manager
        workspace = context.workspace
        wm.progress_begin(0, 100)

        def progress(stage: str, fraction: float) -> None:
            wm.progress_update(int(100 * fraction))
            if workspace is not None:
                workspace.status_text_set(f"ELD denoise: {stage} ({100 * fraction:.0f}%)")

        try:
            summary = denoise_armature(
                context.active_object,
                custom_model_path=prefs.custom_model_path if prefs else "",
                threads=prefs.onnx_threads if prefs else 0,
                report=self.report,
                progress=progress,
                **self.as_keywords(),
            )
        except DenoiseError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            if workspace is not None:
                workspace.status_text_set(None)
        self.report({"INFO"}, summary_line(summary))
        return {"FINISHED"}


class ANIM_OT_eld_joint_map_from_preset(bpy.types.Operator):
    """Fill the armature's custom joint map from a preset, to edit by hand"""

    bl_idname = "anim.eld_joint_map_from_preset"
    bl_label = "Fill Joint Map from Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: bpy.props.StringProperty(name="Preset", default="AUTO")

    @classmethod
    def poll(cls, context):
        return _any_armature_poll(cls, context)

    def execute(self, context):
        from .core.jointset import MODEL_JOINTS
        from .denoise import DenoiseError, joint_map_for

        obj = context.active_object
        try:
            joint_map = joint_map_for(obj, self.preset if self.preset != "CUSTOM" else "AUTO")
        except DenoiseError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        items = obj.data.eld_joint_map
        items.clear()
        for joint in MODEL_JOINTS:
            item = items.add()
            item.joint = joint
            point = joint_map.points.get(joint)
            item.bone = point.bone if point else ""
            item.use_tail = bool(point and point.end == "tail")
        context.scene.eld_settings.joint_map = "CUSTOM"
        self.report({"INFO"}, f"joint map from {joint_map.name}: {len(joint_map.points)} of {len(MODEL_JOINTS)} mapped")
        return {"FINISHED"}


def last_summary(obj) -> dict | None:
    if obj is None or not getattr(obj, "eld_last_summary", ""):
        return None
    try:
        return json.loads(obj.eld_last_summary)
    except ValueError:
        return None


def _original_poll(cls, context) -> bool:
    from .compare import kept_original

    obj = context.active_object
    if obj is None or obj.type != "ARMATURE" or obj.animation_data is None or obj.animation_data.action is None:
        cls.poll_message_set("Select an armature with an action")
        return False
    if kept_original(obj) is None:
        cls.poll_message_set("No kept original of this action (denoise it with Keep Original on)")
        return False
    return True


class ANIM_OT_eld_revert(bpy.types.Operator):
    """Put the kept original action back in place of the cleaned one"""

    bl_idname = "anim.eld_revert"
    bl_label = "Revert to Original"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _original_poll(cls, context)

    def execute(self, context):
        from .compare import revert_to_original

        name = revert_to_original(context.active_object)
        self.report({"INFO"}, f"reverted to the original of {name}")
        return {"FINISHED"}


class ANIM_OT_eld_accept(bpy.types.Operator):
    """Keep the cleaned action and delete the kept original"""

    bl_idname = "anim.eld_accept"
    bl_label = "Accept"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _original_poll(cls, context)

    def execute(self, context):
        from .compare import accept_cleaned

        accept_cleaned(context.active_object)
        self.report({"INFO"}, "kept the cleaned action; the original copy is deleted")
        return {"FINISHED"}


class ANIM_OT_eld_select_bone(bpy.types.Operator):
    """Select this bone and frame its curves in the Graph Editor"""

    bl_idname = "anim.eld_select_bone"
    bl_label = "Select Bone"
    bl_options = {"REGISTER", "UNDO"}

    bone: bpy.props.StringProperty(name="Bone")

    @classmethod
    def poll(cls, context):
        return _any_armature_poll(cls, context)

    def execute(self, context):
        from .compare import frame_bone_curves

        obj = context.active_object
        if self.bone not in obj.pose.bones:
            self.report({"ERROR"}, f"{obj.name!r} has no bone {self.bone!r}")
            return {"CANCELLED"}
        framed = frame_bone_curves(context, obj, self.bone)
        self.report({"INFO"}, f"selected {self.bone}; framed in {framed} Graph Editor(s)")
        return {"FINISHED"}


classes = (
    ANIM_OT_eld_denoise,
    ANIM_OT_eld_joint_map_from_preset,
    ANIM_OT_eld_revert,
    ANIM_OT_eld_accept,
    ANIM_OT_eld_select_bone,
)
register, unregister = bpy.utils.register_classes_factory(classes)
