"""The sidebar panel "Denoise selected action": in the 3D View and the Graph Editor, tab "Mocap"."""

import bpy

from .core.rates import MAX_FPS, MIN_FPS
from .ops import last_summary


def _joint_map_status(layout, obj, preset: str) -> None:
    from .core.jointset import MODEL_JOINTS
    from .denoise import DenoiseError, joint_map_for

    try:
        resolved = joint_map_for(obj, preset).resolve([b.name for b in obj.data.bones])
    except DenoiseError as exc:
        layout.label(text=str(exc), icon="ERROR")
        return
    mapped = int(resolved.mapped.sum())
    icon = "CHECKMARK" if mapped == len(MODEL_JOINTS) else "INFO"
    layout.label(text=f"Joints mapped: {mapped} of {len(MODEL_JOINTS)}", icon=icon)
    if resolved.missing:
        layout.label(text="Missing: " + ", ".join(resolved.missing[:6]) + (" ..." if len(resolved.missing) > 6 else ""))


_model_labels: dict[tuple, tuple[str, str]] = {}


def _model_text(path: str, threads: int) -> tuple[str, str]:
    """(text, icon) describing a model; cached per file and modification time, failures included,
    so a redraw never loads a model twice (the session itself is shared with the operator)."""
    import os

    from .inference import ModelError, load_model, model_file

    file = model_file(path)
    try:
        key = (file, os.path.getmtime(file), threads)
    except OSError:
        return f"model file not found: {file}", "ERROR"
    if key not in _model_labels:
        try:
            denoiser = load_model(path, threads)
            text = f"Model: {denoiser.name} {denoiser.version} ({denoiser.settings.window}-frame windows)"
            _model_labels[key] = (text, "NONE")
        except ModelError as exc:
            _model_labels[key] = (str(exc), "ERROR")
    return _model_labels[key]


def _model_label(layout, model: str, context) -> None:
    addon = context.preferences.addons.get(__package__)
    prefs = addon.preferences if addon else None
    path = bpy.path.abspath(prefs.custom_model_path) if (prefs and model == "CUSTOM") else model
    if model == "CUSTOM" and not path:
        layout.label(text="No custom model file set in the preferences", icon="ERROR")
        return
    text, icon = _model_text(path, prefs.onnx_threads if prefs else 0)
    layout.label(text=text, icon=icon)


def draw_denoise_panel(layout, context) -> None:
    settings = context.scene.eld_settings
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        layout.label(text="Select an armature", icon="ARMATURE_DATA")
        return
    action = obj.animation_data.action if obj.animation_data else None
    col = layout.column(align=True)
    col.label(text=f"Armature: {obj.name}", icon="ARMATURE_DATA")
    if action is None:
        col.label(text="No action", icon="ERROR")
    else:
        start, end = action.frame_range
        scene = context.scene
        col.label(text=f"Action: {action.name}", icon="ACTION")
        fps = scene.render.fps / scene.render.fps_base
        col.label(text=f"Frames {int(start)}-{int(end)} at {fps:.4g} fps")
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
    for name in ("only_selected", "fill_gaps", "enforce_bone_lengths", "keep_original"):
        layout.prop(settings, name)
    layout.operator("anim.eld_denoise", icon="MOD_SMOOTH")

    summary = last_summary(obj)
    if summary:
        box = layout.box()
        box.label(text="Last run", icon="INFO")
        box.label(text=f"{summary['frames']} frames, {summary['seconds']:.2f} s")
        box.label(text=f"Gaps filled: {summary['gaps_filled']}, spikes: {summary['spikes_filled']}")
        mean, worst = summary["mean_correction_cm"], summary["max_correction_cm"]
        box.label(text=f"Correction: mean {mean:.2f} cm, max {worst:.2f} cm")
        box.label(
            text=f"Bone-length error: {summary['bone_length_error_before_cm']:.2f} -> "
            f"{summary['bone_length_error_after_cm']:.2f} cm"
        )


def draw_compare_panel(layout, context, most_changed: int = 5) -> None:
    """Compare with the original: the toggle, the most changed bones, revert and accept."""
    from .compare import kept_original

    obj = context.active_object
    if obj is None or obj.type != "ARMATURE" or obj.animation_data is None or kept_original(obj) is None:
        layout.label(text="No kept original of this action: denoise with Keep Original on", icon="INFO")
        return
    layout.prop(context.scene.eld_settings, "show_compare")
    layout.label(text=f"Original: {obj.eld_original_action.name}", icon="ACTION")
    summary = last_summary(obj)
    if summary and summary.get("bones"):
        col = layout.column(align=True)
        col.label(text="Most changed (RMS / max cm, frame)")
        for bone in summary["bones"][:most_changed]:
            row = col.row(align=True)
            label = f"{bone['bone']}: {bone['rms_cm']:.2f} / {bone['max_cm']:.2f} @ {bone['max_frame']}"
            row.operator("anim.eld_select_bone", text=label, icon="BONE_DATA").bone = bone["bone"]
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
