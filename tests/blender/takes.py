"""Real CMU takes in Blender for the Blender tier: import, corrupt, snapshot, measure."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import bpy
import numpy as np

from eld_blender.core.bvh import write_bvh
from eld_blender.core.cleanup import Z_UP_TO_Y_UP
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP

REPO = Path(__file__).resolve().parents[2]
BUNDLED = REPO / "tests" / "data"


def import_bvh(path: Path, tmp_path: Path) -> bpy.types.Object:
    """Blender's own BVH importer (plain text only: .gz is unpacked to ``tmp_path`` first)."""
    src = Path(path)
    if src.name.endswith(".gz"):
        plain = Path(tmp_path) / src.name[:-3]
        with gzip.open(src, "rb") as fin, open(plain, "wb") as fout:
            shutil.copyfileobj(fin, fout)
        src = plain
    bpy.ops.import_anim.bvh(filepath=str(src), update_scene_fps=True, update_scene_duration=True)
    return bpy.context.object


def import_motion(motion, tmp_path: Path, name: str = "take") -> bpy.types.Object:
    path = Path(tmp_path) / f"{name}.bvh"
    write_bvh(motion, path)
    return import_bvh(path, tmp_path)


def addon(name: str = ""):
    """The enabled add-on's module (or one of its submodules): ``bl_ext.user_default.eld_blender``."""
    import importlib

    from .conftest import ADDON_MODULE

    return importlib.import_module(f"{ADDON_MODULE}.{name}" if name else ADDON_MODULE)


def fcurves(obj):
    return addon("blender_io").action_fcurves(obj)


def keys_snapshot(obj) -> dict:
    """Every F-curve's keys (co, handles, interpolation) of the object's action, to compare exactly."""
    out = {}
    for fc in fcurves(obj):
        n = len(fc.keyframe_points)
        arrays = []
        for prop, width in (("co", 2), ("handle_left", 2), ("handle_right", 2), ("interpolation", 1)):
            buf = np.empty(n * width, dtype=np.float32 if width == 2 else np.int32)
            fc.keyframe_points.foreach_get(prop, buf)
            arrays.append(buf)
        out[(fc.data_path, fc.array_index)] = arrays
    return out


def same_keys(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        all(x.tobytes() == y.tobytes() for x, y in zip(a[k], b[k], strict=True)) for k in a
    )


def model_positions_in_blender(obj, frames) -> np.ndarray:
    """(frames, 22, 3) the CMU model joints as Blender evaluates them, in BVH axes (Y up), cm."""
    return addon("blender_io").evaluated_model_joints(obj, frames, CMU_BVH_JOINT_MAP) @ Z_UP_TO_Y_UP.T
