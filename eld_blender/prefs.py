"""Add-on preferences: the inference thread count and an optional model file of the user's own."""

import bpy


class EldPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    onnx_threads: bpy.props.IntProperty(
        name="Inference Threads",
        description="CPU threads for the denoiser (0 lets onnxruntime choose)",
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

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "onnx_threads")
        layout.prop(self, "custom_model_path")


classes = (EldPreferences,)
register, unregister = bpy.utils.register_classes_factory(classes)
