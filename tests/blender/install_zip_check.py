"""Run in a fresh process whose environment has no onnxruntime (see test_extension_zip.py):
install the built zip, enable it, denoise a real take through the operator, undo it, print JSON."""

import hashlib
import importlib
import importlib.util
import json
import sys

import numpy as np

zip_path, take_path = sys.argv[1], sys.argv[2]
assert importlib.util.find_spec("onnxruntime") is None, "this environment must not have onnxruntime"

import bpy  # noqa: E402

ADDON = "bl_ext.user_default.eld_blender"


def keys_digest(obj) -> str:
    """A digest of every key (frame, value, handles, interpolation) of the object's action (the
    Blender tier's ``keys_snapshot``, which this process cannot import: the repo is not on its path)."""
    digest = hashlib.sha256()
    curves = importlib.import_module(ADDON + ".blender_io").action_fcurves(obj)
    for fc in sorted(curves, key=lambda c: (c.data_path, c.array_index)):
        digest.update(f"{fc.data_path}[{fc.array_index}]".encode())
        n = len(fc.keyframe_points)
        for prop, width, dtype in (("co", 2, np.float32), ("handle_left", 2, np.float32),
                                   ("handle_right", 2, np.float32), ("interpolation", 1, np.int32)):  # fmt: skip
            buf = np.empty(n * width, dtype=dtype)
            fc.keyframe_points.foreach_get(prop, buf)
            digest.update(buf.tobytes())
    return digest.hexdigest()


bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
import onnxruntime  # noqa: E402  (now from the extension's own wheel)

bpy.ops.import_anim.bvh(filepath=take_path, update_scene_fps=True)
bpy.ops.ed.undo_push(message="imported")  # undo is off at start-up in background mode
bpy.context.scene.frame_current = 2  # a marker step, so the denoise is not the stack's only step
bpy.ops.ed.undo_push(message="marker")
name = bpy.context.object.name
before = keys_digest(bpy.context.object)
result = bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True)
obj = bpy.context.object
summary = json.loads(obj.eld_last_summary)
cleaned = keys_digest(obj)
bpy.ops.ed.undo()
undone = keys_digest(bpy.data.objects[name])  # references are stale after undo: look it up again
print(
    "RESULT "
    + json.dumps(
        {
            "result": sorted(result),
            "blender": bpy.app.version_string,
            "python": "{}.{}".format(*sys.version_info[:2]),
            "onnxruntime": onnxruntime.__file__,
            "addon_enabled": ADDON in bpy.context.preferences.addons,
            "summary": summary,
            "cleaned_changed_keys": cleaned != before,
            "undo_restored_keys": undone == before,
        }
    )
)
