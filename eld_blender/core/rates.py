"""Frame rates (pure numpy): the supported range, the model's rate channel, and resampling.

The shipped model is told the take's rate as one input channel (``rate_channel``) and was trained on
CMU takes sampled at rates across the supported range, with the noise added per captured frame at
that rate (``model_export/data.py``). Resampling here makes those takes, the evaluation's takes at
other rates and the demo's 30 fps take; the add-on itself cleans every take at its own rate.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: A model told the rate cleans a take below this rate at twice its rate, in between frames put in
#: by Catmull-Rom, and hands back its own frames: better than the take's own rate there, for twice
#: the inference (docs/RESULTS.md, "Frame rates"). The pipeline does it; Keep Foot Contacts holds
#: such takes differently.
UPSAMPLE_BELOW_FPS = 50.0
#: The rates the cleanup accepts: film (23.976) to the fastest optical and inertial suits (240).
MIN_FPS, MAX_FPS = 23.97, 240.5


class FrameRateError(ValueError):
    """The take's frame rate is outside what the cleanup supports."""


def check_fps(fps: float) -> float:
    """The rate as a float, or :class:`FrameRateError` saying what is supported."""
    value = float(fps)
    if not np.isfinite(value) or not MIN_FPS <= value <= MAX_FPS:
        raise FrameRateError(
            f"the take runs at {value:.4g} fps; the cleanup supports 23.976 to 240 fps "
            "(change the scene's frame rate, or resample the take)"
        )
    return value


def rate_channel(take_fps: float, model_fps: float) -> float:
    """The value of the model's rate input: log2 of the model's base rate over the take's (0 at the
    base rate, 2 at a quarter of it), so that equal ratios are equal steps."""
    return float(np.log2(model_fps / take_fps))


def resample(values: npt.NDArray, source_fps: float, target_fps: float, start_s: float = 0.0) -> npt.NDArray:
    """(frames, ...) sampled at ``source_fps`` -> (n, ...) at ``target_fps`` from ``start_s`` seconds,
    by Catmull-Rom interpolation (exact at the source frames, smooth between them)."""
    values = np.asarray(values, dtype=np.float64)
    n_source = len(values)
    duration = (n_source - 1) / source_fps - start_s
    n = int(np.floor(duration * target_fps + 1e-9)) + 1 if duration >= 0 else 0
    return sample_at(values, start_s * source_fps + np.arange(n) * (source_fps / target_fps))


def sample_at(values: npt.NDArray, t: npt.NDArray) -> npt.NDArray:
    """(frames, ...) values at fractional frame positions ``t`` (n,), Catmull-Rom; outside the frames
    the ends are held, and the end intervals use a point continued in a straight line beyond them."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 2:
        return np.repeat(values[:1], len(np.atleast_1d(t)), axis=0)
    padded = _padded(values)
    last = len(values) - 1
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, last)
    i = np.floor(t).astype(int) + 1  # into padded; the source frames themselves come out exact (u = 0)
    u = (t - (i - 1)).reshape((-1,) + (1,) * (values.ndim - 1))
    return _catmull_rom(padded[i - 1], padded[i], padded[i + 1], padded[i + 2], u)


def upsample_by(values: npt.NDArray, factor: int) -> npt.NDArray:
    """``sample_at(values, np.arange((frames - 1) * factor + 1) / factor)``, the same numbers for
    finite values, phase by phase over slices: the frames themselves every ``factor``-th, those
    between from their four neighbours (no gathers, a fraction of the time on a long take)."""
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    if n < 2 or factor < 2:
        return sample_at(values, np.arange(max(n - 1, 0) * factor + 1) / factor)
    padded = _padded(values)
    p0, p1, p2, p3 = padded[: n - 1], padded[1:n], padded[2 : n + 1], padded[3 : n + 2]
    out = np.empty(((n - 1) * factor + 1,) + values.shape[1:])
    out[::factor] = values
    steps = np.arange(n - 1)
    for phase in range(1, factor):
        t = (steps * factor + phase) / factor
        u = (t - np.floor(t)).reshape((-1,) + (1,) * (values.ndim - 1))
        out[phase::factor] = _catmull_rom(p0, p1, p2, p3, u)
    return out


def _padded(values: npt.NDArray) -> npt.NDArray:
    """The frames with a point continued in a straight line before the first and (twice) after the last."""
    beyond = 2 * values[-1:] - values[-2:-1]
    return np.concatenate([2 * values[:1] - values[1:2], values, beyond, beyond])


def _catmull_rom(p0, p1, p2, p3, u):
    """The Catmull-Rom curve from ``p1`` (u = 0) to ``p2`` (u = 1)."""
    return p1 + 0.5 * u * ((p2 - p0) + u * ((2 * p0 - 5 * p1 + 4 * p2 - p3) + u * (3 * (p1 - p2) + p3 - p0)))
