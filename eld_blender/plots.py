"""Before/after pictures for the batch (``--plots``), drawn by the overlay's own :func:`draw_curves`.

Three bands, one per joint (left wrist, left knee, head): the joint's height over the take before
(the overlay's ghost colour) and after the cleanup (the cleaned colour), each band scaled to its
own range. Drawn offscreen with Blender's GPU module (headless it is started by a tiny render
first) and saved as PNG: the batch needs no plotting library Blender does not bundle.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .core.jointset import MODEL_JOINTS

GHOST = (1.0, 0.55, 0.1, 0.8)  # the add-on preferences' defaults
CLEANED = (0.1, 0.35, 0.9, 1.0)
JOINTS = ("lHand", "lShin", "head")
BAND = (1000, 180)  # pixels per band


def band_curves(before: npt.NDArray, after: npt.NDArray, joint: str):
    """The two curves of one band and the view rectangle that shows them (frame, height in cm)."""
    from .overlay import Curve

    j = MODEL_JOINTS.index(joint)
    frames = np.arange(len(before), dtype=np.float64)
    heights = np.concatenate([before[:, j, 1], after[:, j, 1]])
    heights = heights[np.isfinite(heights)]
    low, high = (float(heights.min()), float(heights.max())) if heights.size else (0.0, 1.0)
    margin = 0.08 * max(high - low, 1e-3)
    view = (0.0, low - margin, float(max(len(before) - 1, 1)), high + margin)
    curves = [
        Curve(np.stack([frames, before[:, j, 1]], axis=-1), GHOST, 1.5),
        Curve(np.stack([frames, after[:, j, 1]], axis=-1), CLEANED, 2.0),
    ]
    return curves, view


def before_after_png(before: npt.NDArray, after: npt.NDArray, path) -> None:
    """(frames, 22, 3) Y-up model joints before and after -> a PNG of three bands."""
    from .overlay import render_pixels, save_png

    bands = []
    for joint in JOINTS:
        curves, view = band_curves(np.asarray(before), np.asarray(after), joint)
        pixels = render_pixels(curves, view, BAND, background=(1.0, 1.0, 1.0, 1.0))
        pixels[:2] = (0.7, 0.7, 0.7, 1.0)  # a thin rule between bands
        bands.append(pixels)
    save_png(np.concatenate(bands[::-1], axis=0), path)  # image rows start at the bottom
