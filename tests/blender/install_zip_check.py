"""Run in a fresh process whose environment has no onnxruntime (see test_extension_zip.py):
install the built linux zip, enable it, denoise a real take through the operator, print JSON."""

import importlib.util
import json
import sys

zip_path, take_path = sys.argv[1], sys.argv[2]
assert importlib.util.find_spec("onnxruntime") is None, "this environment must not have onnxruntime"

import bpy  # noqa: E402

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import onnxruntime  # noqa: E402  (now from the extension's own wheel)

bpy.ops.import_anim.bvh(filepath=take_path, update_scene_fps=True)
result = bpy.ops.anim.eld_denoise("EXEC_DEFAULT")
obj = bpy.context.object
print(
    "RESULT "
    + json.dumps(
        {
            "result": sorted(result),
            "onnxruntime": onnxruntime.__file__,
            "addon_enabled": "bl_ext.user_default.eld_blender" in bpy.context.preferences.addons,
            "summary": json.loads(obj.eld_last_summary),
        }
    )
)
