"""Blender tier: the real bpy module, in-process, with a throwaway user folder.

``BLENDER_USER_RESOURCES`` must point at a temporary folder before bpy is imported, or Blender
writes into ~/.config/blender. The add-on is laid out as a development extension in that folder
(the package's files and the manifest, linked), so it is enabled exactly as users get it:
``bl_ext.user_default.eld_blender``.
"""

import os
import shutil
import tempfile
from pathlib import Path

_USER = Path(tempfile.mkdtemp(prefix="eld_blender_user_"))
os.environ["BLENDER_USER_RESOURCES"] = str(_USER)

import bpy  # noqa: E402  (after BLENDER_USER_RESOURCES is set)
import pytest  # noqa: E402

# isort: split
import addon_utils  # noqa: E402  (Blender's own module, importable only after bpy)

from tools.dev_extension import ADDON_MODULE, install_development_extension  # noqa: E402

install_development_extension(_USER)


def enable_addon():
    module = addon_utils.enable(ADDON_MODULE, default_set=True, handle_error=_raise)
    assert module is not None, "the add-on failed to enable"
    return module


def disable_addon():
    addon_utils.disable(ADDON_MODULE, default_set=True, handle_error=_raise)


def _raise(exc):
    raise exc


@pytest.fixture
def blender():
    """A factory-fresh, empty Blender with the add-on enabled; disabled again afterwards."""
    bpy.ops.wm.read_factory_settings(use_empty=True)  # this unregisters add-ons: enable ours after it
    enable_addon()
    yield bpy
    if ADDON_MODULE in bpy.context.preferences.addons:
        disable_addon()


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_USER, ignore_errors=True)
