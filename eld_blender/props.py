"""Settings: the panel's options on the scene, the joint map and last result on the armature."""

import bpy

from .core.jointmaps import PRESETS
from .core.jointset import MODEL_JOINTS

MODEL_ITEMS = [
    ("eld", "ELD", "The shipped default model (adaptive smoothing, heading, mask input)"),
    ("eld_paper", "ELD (paper)", "The paper's configuration, for comparison"),
    ("CUSTOM", "Custom File", "The model file set in the add-on preferences"),
]
RANGE_ITEMS = [
    ("ACTION", "Whole Action", "Every keyed frame of the action"),
    ("SCENE", "Scene Range", "The scene's start and end frames"),
    ("CUSTOM", "Custom", "The frames given below"),
]
JOINT_MAP_ITEMS = (
    [("AUTO", "Automatic", "The preset that matches the most bones")]
    + [
        (
            name,
            name.replace("_", " ").upper() if name == "cmu_bvh" else name.title(),
            f"Bone names of the {name} preset",
        )
        for name in PRESETS
    ]
    + [("CUSTOM", "Custom", "The map stored on this armature")]
)


def denoise_options(cls):
    """Add the operator's options to a class (the operator and the scene settings share them)."""
    if "__annotations__" not in cls.__dict__:
        cls.__annotations__ = {}
    cls.__annotations__.update(
        model=bpy.props.EnumProperty(name="Model", items=MODEL_ITEMS, default="eld"),
        strength=bpy.props.FloatProperty(
            name="Strength",
            description="Blend between the original (0) and the cleaned motion (1)",
            default=1.0,
            min=0.0,
            max=1.0,
            subtype="FACTOR",
        ),
        frame_range=bpy.props.EnumProperty(name="Frames", items=RANGE_ITEMS, default="ACTION"),
        frame_start=bpy.props.IntProperty(name="Start", default=1),
        frame_end=bpy.props.IntProperty(name="End", default=250),
        only_selected=bpy.props.BoolProperty(
            name="Selected Bones Only",
            description="Write only the selected bones (the others keep their keys)",
            default=False,
        ),
        fill_gaps=bpy.props.BoolProperty(
            name="Fill Gaps",
            description="Missing keys, NaN keys, spikes and stretched bones go in as missing, for the model to fill",
            default=True,
        ),
        enforce_bone_lengths=bpy.props.BoolProperty(
            name="Enforce Bone Lengths",
            description="Put cleaned joints back at the rest pose's bone lengths",
            default=True,
        ),
        keep_original=bpy.props.BoolProperty(
            name="Keep Original",
            description="Keep a copy of the action as it was (fake user), to compare and revert",
            default=True,
        ),
        joint_map=bpy.props.EnumProperty(name="Joint Map", items=JOINT_MAP_ITEMS, default="AUTO"),
    )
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
