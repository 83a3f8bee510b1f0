"""Before/after pictures for the batch (``--plots``), drawn by the overlay's own :func:`draw_curves`.

Three bands, one per joint (left wrist, left knee, head): the joint's height over the take before
(the overlay's ghost colour) and after the cleanup (the cleaned colour), each band scaled to its
own range. Then per foot two more: its ankle's height and its slide over the floor (cm a frame,
measured as the summary's foot skate), with the frames the foot is planted (found on the cleaned
take) shaded. Drawn offscreen with Blender's GPU module (headless it is started by a tiny render
first) and saved as PNG: the batch needs no plotting library Blender does not bundle.
"""

from __future__ import annotations

import bpy
import numpy as np
import numpy.typing as npt

from .core.contacts import FOOT_POINTS, contact_frames, floor_slide_cm
from .core.jointset import MODEL_JOINTS
from .overlay import Curve, draw_curves

#: The batch draws where no add-on preferences exist (a factory-started Blender): fixed colours, the
#: original in the overlay's default ghost colour.
GHOST = (1.0, 0.55, 0.1, 0.8)
CLEANED = (0.1, 0.35, 0.9, 1.0)
JOINTS = ("lHand", "lShin", "head")
BAND = (1000, 180)  # pixels per band
PLANTED = (0.85, 0.95, 0.85, 1.0)  # the background of the frames a foot is planted
WHITE = (1.0, 1.0, 1.0, 1.0)


def band_curves(before: npt.NDArray, after: npt.NDArray, joint: str):
    """The two curves of one band and the view rectangle that shows them (frame, height in cm)."""
    j = MODEL_JOINTS.index(joint)
    return value_curves(before[:, j, 1], after[:, j, 1])


def value_curves(before: npt.NDArray, after: npt.NDArray):
    """Two (frames,) series as the before and after curves of a band, and its view rectangle."""
    frames = np.arange(len(before), dtype=np.float64)
    values = np.concatenate([before, after])
    values = values[np.isfinite(values)]
    low, high = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    margin = 0.08 * max(high - low, 1e-3)
    view = (0.0, low - margin, float(max(len(before) - 1, 1)), high + margin)
    curves = [
        Curve(np.stack([frames, before], axis=-1), GHOST, 1.5),
        Curve(np.stack([frames, after], axis=-1), CLEANED, 2.0),
    ]
    return curves, view


def shade_frames(pixels: npt.NDArray, frames_on: npt.NDArray[np.bool_], colour=PLANTED) -> npt.NDArray:
    """The band's background behind the frames in ``frames_on`` (the band spans every frame) shaded."""
    width = pixels.shape[1]
    frame_of_column = np.round(np.arange(width) / max(width - 1, 1) * (len(frames_on) - 1)).astype(int)
    background = np.all(pixels == WHITE, axis=-1) & frames_on[frame_of_column][None, :]
    pixels[background] = colour
    return pixels


def feet_bands(before: npt.NDArray, after: npt.NDArray, fps: float) -> list[npt.NDArray]:
    """Per foot: its ankle's height and its slide (cm a frame), the planted frames shaded."""
    contacts = contact_frames(after, fps)
    bands = []
    for ankle, toe in FOOT_POINTS.values():
        planted = contacts[ankle] | contacts[toe]
        slides = [floor_slide_cm(p[:, ankle], fps) for p in (before, after)]
        for curves, view in (value_curves(before[:, ankle, 1], after[:, ankle, 1]), value_curves(*slides)):
            bands.append(shade_frames(render_pixels(curves, view, BAND, background=WHITE), planted))
    return bands


def before_after_png(before: npt.NDArray, after: npt.NDArray, path, fps: float | None = None) -> None:
    """(frames, 22, 3) Y-up model joints before and after -> a PNG of three bands, and with ``fps``
    (where both feet are mapped) four more for the feet."""
    before, after = np.asarray(before), np.asarray(after)
    bands = [render_pixels(*band_curves(before, after, joint), BAND, background=WHITE) for joint in JOINTS]
    feet = [j for pair in FOOT_POINTS.values() for j in pair]
    if fps is not None and np.isfinite(after[:, feet]).all():
        bands += feet_bands(before, after, fps)
    for pixels in bands:
        pixels[:2] = (0.7, 0.7, 0.7, 1.0)  # a thin rule between bands
    save_png(np.concatenate(bands[::-1], axis=0), path)  # image rows start at the bottom


_gpu_ready = False


def ensure_gpu() -> None:
    """Headless Blender has no GPU context until a render engine has started it once."""
    global _gpu_ready
    if _gpu_ready or not bpy.app.background:
        return
    import gpu

    try:
        gpu.types.GPUOffScreen(4, 4).free()
    except Exception:  # "GPU functions for drawing are not available in background mode"
        scene = bpy.data.scenes.new("eld_gpu_start")
        try:
            scene.render.engine = "BLENDER_WORKBENCH"
            scene.render.resolution_x = scene.render.resolution_y = 4
            camera = bpy.data.objects.new("eld_gpu_start", bpy.data.cameras.new("eld_gpu_start"))
            scene.collection.objects.link(camera)
            scene.camera = camera
            with bpy.context.temp_override(scene=scene):
                bpy.ops.render.render(scene=scene.name)
        finally:
            data = scene.camera.data if scene.camera else None
            if scene.camera:
                bpy.data.objects.remove(scene.camera)
            if data:
                bpy.data.cameras.remove(data)
            bpy.data.scenes.remove(scene)
    _gpu_ready = True


def render_pixels(curves: list[Curve], view, size: tuple[int, int], background=(1.0, 1.0, 1.0, 1.0)) -> npt.NDArray:
    """(h, w, 4) float RGBA of :func:`draw_curves` drawn offscreen."""
    import gpu

    ensure_gpu()
    offscreen = gpu.types.GPUOffScreen(size[0], size[1])
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=background)
            # A render may leave depth test, culling or scissor on (it does on 4.2): a clean 2D state.
            gpu.state.viewport_set(0, 0, size[0], size[1])
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            gpu.state.face_culling_set("NONE")
            gpu.state.scissor_test_set(False)
            gpu.state.color_mask_set(True, True, True, True)
            draw_curves(curves, view, size)
            buffer = framebuffer.read_color(0, 0, size[0], size[1], 4, 0, "FLOAT")
        buffer.dimensions = size[0] * size[1] * 4
        return np.array(buffer, dtype=np.float32).reshape(size[1], size[0], 4)
    finally:
        offscreen.free()


def save_png(pixels: npt.NDArray, path) -> None:
    """(h, w, 4) float RGBA -> a PNG file, through a Blender image."""
    height, width = pixels.shape[:2]
    image = bpy.data.images.new("eld_picture", width, height, alpha=True)
    try:
        image.pixels.foreach_set(np.ascontiguousarray(pixels, dtype=np.float32).reshape(-1))
        image.filepath_raw = str(path)
        image.file_format = "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)
