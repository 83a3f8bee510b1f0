"""Add-on preferences: the thread count (inference and pose stages) and an optional model file of the user's own."""

import bpy


class EldPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    onnx_threads: bpy.props.IntProperty(
        name="Threads",
        description="CPU threads for the denoiser and the pose stages (0: every core)",
        default=0,
        min=0,
        max=64,
    )
    custom_model_path: bpy.props.StringProperty(
        name="Custom Model",
        description="An exported ELD .onnx file to offer beside the shipped models",
        subtype="FILE_PATH",
        default="",
    )

    ghost_color: bpy.props.FloatVectorProperty(
        name="Original Curve Colour",
        description="Colour of the original curves drawn behind the cleaned ones",
        subtype="COLOR",
        size=3,
        min=0.0,
        max=1.0,
        default=(1.0, 0.55, 0.1),
    )
    ghost_opacity: bpy.props.FloatProperty(
        name="Original Curve Opacity", min=0.0, max=1.0, default=0.45, subtype="FACTOR"
    )
    ghost_width: bpy.props.FloatProperty(name="Original Curve Width", min=0.5, max=6.0, default=2.0)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "onnx_threads")
        layout.prop(self, "custom_model_path")
        box = layout.box()
        box.label(text="Compare with original")
        for name in ("ghost_color", "ghost_opacity", "ghost_width"):
            box.prop(self, name)


def addon_preferences(context=None) -> EldPreferences | None:
    """This add-on's preferences (None where it is not enabled, as in a batch that registered it)."""
    addon = (context or bpy.context).preferences.addons.get(__package__)
    return addon.preferences if addon else None


def preference_options(context=None) -> dict:
    """The denoise options that the preferences give (see core.options.DenoiseOptions)."""
    prefs = addon_preferences(context)
    if prefs is None:
        return {}
    path = bpy.path.abspath(prefs.custom_model_path) if prefs.custom_model_path else ""
    return dict(custom_model_path=path, threads=prefs.onnx_threads)


classes = (EldPreferences,)
register, unregister = bpy.utils.register_classes_factory(classes)
