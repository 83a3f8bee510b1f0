"""Settings: the panel's options on the scene, the joint map and last result on the armature."""

import bpy

from .core.jointset import MODEL_JOINTS
from .core.options import shown_fields


def _property(f):
    """The bpy property of one :class:`DenoiseOptions` field."""
    meta = f.metadata
    common = dict(name=meta["label"], description=meta["description"], default=f.default)
    if "items" in meta:
        return bpy.props.EnumProperty(items=list(meta["items"]), **common)
    if isinstance(f.default, bool):
        return bpy.props.BoolProperty(**common)
    if isinstance(f.default, float):
        return bpy.props.FloatProperty(min=meta["low"], max=meta["high"], subtype=meta.get("subtype", "NONE"), **common)
    return bpy.props.IntProperty(**common)


def denoise_options(cls):
    """Add the shown options to a class (the operator and the scene settings share them)."""
    if "__annotations__" not in cls.__dict__:
        cls.__annotations__ = {}
    cls.__annotations__.update({f.name: _property(f) for f in shown_fields()})
    return cls


@denoise_options
class EldSettings(bpy.types.PropertyGroup):
    """The panel's options (copied into the operator when the button is pressed)."""

    show_compare: bpy.props.BoolProperty(
        name="Compare with Original",
        description="Draw the original curves as ghosts in the Graph Editor",
        default=True,
    )


class EldJointMapItem(bpy.types.PropertyGroup):
    joint: bpy.props.EnumProperty(name="Joint", items=[(j, j, "") for j in MODEL_JOINTS])
    bone: bpy.props.StringProperty(name="Bone", description="The armature bone this model joint sits on")
    use_tail: bpy.props.BoolProperty(name="Tail", description="Use the bone's tail instead of its head")


classes = (EldSettings, EldJointMapItem)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.eld_settings = bpy.props.PointerProperty(type=EldSettings)
    bpy.types.Armature.eld_joint_map = bpy.props.CollectionProperty(type=EldJointMapItem)
    bpy.types.Object.eld_original_action = bpy.props.PointerProperty(
        type=bpy.types.Action, name="Original Action", description="The action as it was before denoising"
    )
    bpy.types.Object.eld_cleaned_action = bpy.props.PointerProperty(
        type=bpy.types.Action, name="Cleaned Action", description="The action the kept original is the original of"
    )
    bpy.types.Object.eld_last_summary = bpy.props.StringProperty(name="Last Denoise", default="")


def unregister():
    del bpy.types.Object.eld_last_summary
    del bpy.types.Object.eld_cleaned_action
    del bpy.types.Object.eld_original_action
    del bpy.types.Armature.eld_joint_map
    del bpy.types.Scene.eld_settings
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
