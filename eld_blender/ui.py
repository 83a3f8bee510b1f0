"""The sidebar panel "Denoise selected action": in the 3D View and the Graph Editor, tab "Mocap"."""

import bpy

from .blender_io import (
    action_frames,
    action_name,
    armature_action_problem,
    armature_problem,
    bone_names,
    kept_original,
    last_summary,
    original_action_name,
    scene_fps,
)
from .core.detect import fault_words
from .core.options import shown_fields
from .core.rates import MAX_FPS, MIN_FPS
from .prefs import preference_options


def _joint_map_status(layout, obj, preset: str) -> None:
    from .core.jointset import MODEL_JOINTS
    from .denoise import DenoiseError, joint_map_for

    try:
        resolved = joint_map_for(obj, preset).resolve(bone_names(obj))
    except DenoiseError as exc:
        layout.label(text=str(exc), icon="ERROR")
        return
    mapped = int(resolved.mapped.sum())
    icon = "CHECKMARK" if mapped == len(MODEL_JOINTS) else "INFO"
    layout.label(text=f"Joints mapped: {mapped} of {len(MODEL_JOINTS)}", icon=icon)
    if resolved.missing:
        layout.label(text="Missing: " + ", ".join(resolved.missing[:6]) + (" ..." if len(resolved.missing) > 6 else ""))


def _model_label(layout, model: str, context) -> None:
    """The model's name and version once it has run; a draw never loads one."""
    import os

    from .inference import loaded_model, model_file

    path = preference_options(context).get("custom_model_path", "") if model == "CUSTOM" else model
    if not path:
        layout.label(text="No custom model file set in the preferences", icon="ERROR")
        return
    if not os.path.isfile(model_file(path)):
        layout.label(text=f"Model file not found: {model_file(path)}", icon="ERROR")
        return
    denoiser = loaded_model(path)
    if denoiser is None:
        layout.label(text=f"Model: {os.path.basename(model_file(path))} (loaded when it first runs)")
    else:
        layout.label(text=f"Model: {denoiser.name} {denoiser.version} ({denoiser.settings.window}-frame windows)")


def draw_denoise_panel(layout, context) -> None:
    settings = context.scene.eld_settings
    obj = context.active_object
    if armature_problem(obj):
        layout.label(text=armature_problem(obj), icon="ARMATURE_DATA")
        return
    col = layout.column(align=True)
    col.label(text=f"Armature: {obj.name}", icon="ARMATURE_DATA")
    if armature_action_problem(obj):
        col.label(text="No action", icon="ERROR")
    else:
        start, end = action_frames(obj)
        col.label(text=f"Action: {action_name(obj)}", icon="ACTION")
        fps = scene_fps(context.scene)
        col.label(text=f"Frames {start}-{end} at {fps:.4g} fps")
        if not MIN_FPS <= fps <= MAX_FPS:
            col.label(text="Rate outside 23.976-240 fps: not cleaned", icon="ERROR")
    _joint_map_status(col, obj, settings.joint_map)
    _model_label(col, settings.model, context)

    layout.prop(settings, "model")
    layout.prop(settings, "strength")
    layout.prop(settings, "frame_range")
    if settings.frame_range == "CUSTOM":
        row = layout.row(align=True)
        row.prop(settings, "frame_start")
        row.prop(settings, "frame_end")
    layout.prop(settings, "joint_map")
    row = layout.row(align=True)
    row.operator("anim.eld_joint_map_from_preset", text="Edit Joint Map").preset = settings.joint_map
    if settings.joint_map == "CUSTOM" and len(obj.data.eld_joint_map):
        box = layout.box()
        for item in obj.data.eld_joint_map:
            row = box.row(align=True)
            row.label(text=item.joint)
            row.prop_search(item, "bone", obj.data, "bones", text="")
            row.prop(item, "use_tail", text="Tail")
    for f in shown_fields():  # the switches, each as the options define it, with the values they turn on
        if isinstance(f.default, bool):
            layout.prop(settings, f.name)
        elif "turns_on" in f.metadata and getattr(settings, f.metadata["turns_on"]):
            layout.row().prop(settings, f.name)
    layout.operator("anim.eld_denoise", icon="MOD_SMOOTH")

    summary = last_summary(obj)
    if summary:
        box = layout.box()
        box.label(text="Last run", icon="INFO")
        box.label(text=f"{summary['frames']} frames, {summary['seconds']:.2f} s")
        box.label(text=f"Gaps filled: {summary['gaps_filled']}, spikes: {summary['spikes_filled']}")
        if fault_words(summary):
            box.label(
                text=fault_words(summary).capitalize(), icon="ERROR" if summary.get("fault_frames_repaired") else "NONE"
            )
        mean, worst = summary["mean_correction_cm"], summary["max_correction_cm"]
        box.label(text=f"Correction: mean {mean:.2f} cm, max {worst:.2f} cm")
        box.label(
            text=f"Bone-length error: {summary['bone_length_error_before_cm']:.2f} -> "
            f"{summary['bone_length_error_after_cm']:.2f} cm"
        )


def draw_compare_panel(layout, context, most_changed: int = 5) -> None:
    """Compare with the original: the toggle, the most changed bones, revert and accept."""
    obj = context.active_object
    if kept_original(obj) is None:
        layout.label(text="No kept original of this action: denoise with Keep Original on", icon="INFO")
        return
    layout.prop(context.scene.eld_settings, "show_compare")
    layout.label(text=f"Original: {original_action_name(obj)}", icon="ACTION")
    summary = last_summary(obj)
    if summary and summary.get("bones"):
        col = layout.column(align=True)
        col.label(text="Most changed (RMS / max cm, frame)")
        for bone in summary["bones"][:most_changed]:  # bones with faults repaired first
            row = col.row(align=True)
            label = f"{bone['bone']}: {bone['rms_cm']:.2f} / {bone['max_cm']:.2f} @ {bone['max_frame']}"
            faulty = bone.get("fault_frames", 0)
            label += f", fault on {faulty} frames" if faulty else ""
            icon = "ERROR" if faulty else "BONE_DATA"
            row.operator("anim.eld_select_bone", text=label, icon=icon).bone = bone["bone"]
    row = layout.row(align=True)
    row.operator("anim.eld_revert", icon="LOOP_BACK")
    row.operator("anim.eld_accept", icon="CHECKMARK")


class _MocapSidebar:
    """The "Mocap" tab of a sidebar; subclasses name the space and what they draw."""

    bl_region_type = "UI"
    bl_category = "Mocap"
    draw_function = staticmethod(draw_denoise_panel)

    def draw(self, context):
        self.draw_function(self.layout, context)


class VIEW3D_PT_eld_denoise(_MocapSidebar, bpy.types.Panel):
    bl_label = "Denoise selected action"
    bl_space_type = "VIEW_3D"


class GRAPH_PT_eld_denoise(_MocapSidebar, bpy.types.Panel):
    bl_label = "Denoise selected action"
    bl_space_type = "GRAPH_EDITOR"


class GRAPH_PT_eld_compare(_MocapSidebar, bpy.types.Panel):
    bl_label = "Compare with original"
    bl_space_type = "GRAPH_EDITOR"
    draw_function = staticmethod(draw_compare_panel)


class VIEW3D_PT_eld_compare(_MocapSidebar, bpy.types.Panel):
    bl_label = "Compare with original"
    bl_space_type = "VIEW_3D"
    bl_options = {"DEFAULT_CLOSED"}
    draw_function = staticmethod(draw_compare_panel)


classes = (VIEW3D_PT_eld_denoise, GRAPH_PT_eld_denoise, GRAPH_PT_eld_compare, VIEW3D_PT_eld_compare)
register, unregister = bpy.utils.register_classes_factory(classes)
