"""The add-on registers and unregisters cleanly, repeatedly, in the real Blender."""

import os

import bpy
import numpy

from .conftest import ADDON_MODULE, disable_addon, enable_addon


def _registered() -> bool:
    addon = bpy.context.preferences.addons.get(ADDON_MODULE)
    return addon is not None and addon.preferences is not None


def test_register_and_unregister_twice(blender):
    assert _registered()
    prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
    assert prefs.onnx_threads == 0 and prefs.custom_model_path == ""
    for _ in range(2):
        disable_addon()
        assert ADDON_MODULE not in bpy.context.preferences.addons
        enable_addon()
        assert _registered()
    prefs = bpy.context.preferences.addons[ADDON_MODULE].preferences
    prefs.onnx_threads = 3  # settings are real properties of the registered class
    assert bpy.context.preferences.addons[ADDON_MODULE].preferences.onnx_threads == 3


def test_running_blender_is_the_version_under_test():
    expected = os.environ.get("ELD_EXPECT_BLENDER")  # the Makefile says which venv it runs: 4.2, 4.5, 5.0, 5.3
    assert expected, "run the Blender tier through make (make test-blender50 ...): it names the Blender it expects"
    assert bpy.app.version_string.startswith(expected), bpy.app.version_string
    numpy_expected = os.environ.get("ELD_EXPECT_NUMPY")  # the numpy Blender bundles: 1.26 up to 5.0, 2.x from 5.1
    assert numpy_expected and numpy.__version__.startswith(numpy_expected), numpy.__version__
    assert bpy.app.version >= (4, 2, 0)
    assert bpy.app.binary_path == ""  # running as a module
