"""The comparison overlay: the original curves drawn as faded ghosts in the Graph Editor.

The drawing is :func:`draw_curves`, a function of the curves (polylines in graph coordinates with
a colour each), the view rectangle and the region size, so it draws the same into a Graph Editor
region (through the draw handler) and offscreen into the batch's pictures (``plots.render_pixels``).
The draw handler holds no reference to Blender data: each redraw looks up the active armature, its
action and the kept original (``Object.eld_original_action``) again, so undo, redo, file reload and
add-on re-enabling never leave it pointing at freed data.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
import numpy.typing as npt

from .blender_io import (
    action_fcurves,
    curve_identity,
    curve_keys,
    display_scale,
    kept_original,
    matching_curves,
    visible_fcurves,
)
from .prefs import addon_preferences


@dataclass(frozen=True)
class Curve:
    points: npt.NDArray[np.float64]  # (n, 2) graph coordinates: frame, value
    color: tuple[float, float, float, float]
    width: float = 1.5


def graph_to_pixels(points: npt.NDArray, view: tuple[float, float, float, float], size: tuple[int, int]) -> npt.NDArray:
    """(n, 2) graph coordinates -> region pixels, for view (xmin, ymin, xmax, ymax) and size (w, h)."""
    xmin, ymin, xmax, ymax = view
    width, height = size
    out = np.empty((len(points), 2))
    out[:, 0] = (points[:, 0] - xmin) / max(xmax - xmin, 1e-12) * width
    out[:, 1] = (points[:, 1] - ymin) / max(ymax - ymin, 1e-12) * height
    return out


def _pixel_projection(size: tuple[int, int]):
    from mathutils import Matrix

    width, height = size
    return Matrix(
        ((2.0 / width, 0.0, 0.0, -1.0), (0.0, 2.0 / height, 0.0, -1.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
    )


def draw_curves(curves: list[Curve], view: tuple[float, float, float, float], size: tuple[int, int]) -> None:
    """Draw polylines in pixel space of a region (or offscreen buffer) of ``size`` showing ``view``."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    gpu.state.blend_set("ALPHA")
    with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
        gpu.matrix.load_identity()
        gpu.matrix.load_projection_matrix(_pixel_projection(size))
        for curve in curves:
            if len(curve.points) < 2:
                continue
            pixels = graph_to_pixels(curve.points, view, size)
            coords = np.zeros((len(pixels), 3), dtype=np.float32)
            coords[:, :2] = pixels
            batch = batch_for_shader(shader, "LINE_STRIP", {"pos": coords})
            shader.uniform_float("viewportSize", (float(size[0]), float(size[1])))
            shader.uniform_float("lineWidth", curve.width)
            shader.uniform_float("color", curve.color)
            batch.draw(shader)
    gpu.state.blend_set("NONE")


# --- ghost curves for the Graph Editor -----------------------------------------------------------


#: The original's keys, read once per curve and kept while the same original is shown: a redraw
#: then slices arrays instead of reading every key of every curve again, which a long take would
#: feel on every redraw. Keyed by the original's address, which undo and file loading change, so
#: they never serve stale keys.
_ghost_keys: dict[tuple, npt.NDArray[np.float64]] = {}
_ghost_owner: list[int] = [0]


def _cached_keys(original, ghost) -> npt.NDArray[np.float64]:
    owner = original.as_pointer()
    if _ghost_owner[0] != owner:
        _ghost_keys.clear()
        _ghost_owner[0] = owner
    key = curve_identity(ghost)
    if key not in _ghost_keys:
        _ghost_keys[key] = curve_keys(ghost).astype(np.float64)
    return _ghost_keys[key]


def ghost_curves(obj, frames: tuple[float, float], color, width: float = 1.5, space=None, scene=None) -> list[Curve]:
    """The kept original's curves matching the visible cleaned ones, over ``frames`` (first, last)."""
    original = kept_original(obj)
    if original is None:
        return []
    scene = scene or bpy.context.scene
    out = []
    for fc, ghost in matching_curves(visible_fcurves(obj, space), action_fcurves(obj, original) or []):
        keys = _cached_keys(original, ghost)
        start = np.searchsorted(keys[:, 0], frames[0] - 1, side="left")  # keys are sorted by frame
        stop = np.searchsorted(keys[:, 0], frames[1] + 1, side="right")
        points = keys[start:stop].copy()
        points[:, 1] *= display_scale(fc, scene)
        out.append(Curve(points, tuple(color), width))
    return out


def draw_handler() -> None:
    """The Graph Editor's draw callback: ghosts of the original behind the cleaned curves."""
    context = bpy.context
    settings = getattr(context.scene, "eld_settings", None)
    obj = context.active_object
    region = context.region
    if settings is None or not settings.show_compare or region is None or kept_original(obj) is None:
        return
    prefs = addon_preferences()
    color = tuple(prefs.ghost_color[:3]) + (prefs.ghost_opacity,) if prefs else (0.6, 0.6, 0.6, 0.35)
    xmin, ymin = region.view2d.region_to_view(0, 0)
    xmax, ymax = region.view2d.region_to_view(region.width, region.height)
    curves = ghost_curves(obj, (xmin, xmax), color, prefs.ghost_width if prefs else 1.5, context.space_data)
    draw_curves(curves, (xmin, ymin, xmax, ymax), (region.width, region.height))


_handle = None


def register() -> None:
    global _handle
    if _handle is None:
        _handle = bpy.types.SpaceGraphEditor.draw_handler_add(draw_handler, (), "WINDOW", "POST_VIEW")


def unregister() -> None:
    global _handle
    _ghost_keys.clear()
    if _handle is not None:
        bpy.types.SpaceGraphEditor.draw_handler_remove(_handle, "WINDOW")
        _handle = None
