"""Comparing the cleaned action with the kept original, and taking the cleanup back (bpy layer)."""

from __future__ import annotations

import bpy

from .blender_io import action_fcurves, assign_action, select_only_bone


def kept_original(obj):
    """The kept original of the object's current action, or None (none kept, or it belongs to
    another action the object played when it was denoised)."""
    original = getattr(obj, "eld_original_action", None)
    anim = obj.animation_data
    if original is None or anim is None or anim.action is None or obj.eld_cleaned_action != anim.action:
        return None
    return original


def revert_to_original(obj) -> str:
    """The kept original becomes the action again, under the cleaned action's name; the cleaned one
    is deleted when nothing else uses it. Returns the action's name."""
    original = obj.eld_original_action
    cleaned = obj.animation_data.action
    name = cleaned.name
    assign_action(obj, original)
    original.use_fake_user = False
    obj.eld_original_action = obj.eld_cleaned_action = None
    obj.eld_last_summary = ""
    if cleaned.users == 0:
        bpy.data.actions.remove(cleaned)
    original.name = name
    return name


def accept_cleaned(obj) -> None:
    """Keep the cleaned action; delete the kept original."""
    original = obj.eld_original_action
    obj.eld_original_action = obj.eld_cleaned_action = None
    original.use_fake_user = False
    if original.users == 0:
        bpy.data.actions.remove(original)


def frame_bone_curves(context, obj, name: str) -> int:
    """Select ``name`` and only its F-curves, and frame them in every Graph Editor of the window;
    returns how many Graph Editors were framed."""
    select_only_bone(obj, name)
    prefix = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
    for fc in action_fcurves(obj) or []:
        mine = fc.data_path.startswith(prefix)
        fc.select = mine
        n = len(fc.keyframe_points)
        fc.keyframe_points.foreach_set("select_control_point", [mine] * n)
    framed = 0
    window = context.window
    if window is None or window.screen is None:
        return framed
    for area in window.screen.areas:
        if area.type != "GRAPH_EDITOR":
            continue
        region = next((r for r in area.regions if r.type == "WINDOW"), None)
        if region is None:
            continue
        with context.temp_override(window=window, area=area, region=region):
            if bpy.ops.graph.view_selected.poll():
                bpy.ops.graph.view_selected()
                framed += 1
    return framed
