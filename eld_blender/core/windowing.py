"""Split a take into overlapping windows and blend per-window results back (pure numpy).

Windows start every ``hop`` frames and the last one is aligned to the take's end, so a take of
at least one window needs no padding. A shorter take is padded by repeating its last frame.
Blending is overlap-add with a raised-cosine cross-fade over the overlaps, normalised by the
summed weights, so an identity model gives back the input exactly.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def window_starts(n_frames: int, window: int, hop: int) -> npt.NDArray[np.int64]:
    """First frame of each window. A take shorter than ``window`` has one window at 0."""
    if window < 1 or hop < 1 or hop > window:
        raise ValueError(f"need 1 <= hop <= window, got window={window}, hop={hop}")
    if n_frames < 1:
        raise ValueError("a take needs at least one frame")
    if n_frames <= window:
        return np.zeros(1, dtype=np.int64)
    starts = np.arange(0, n_frames - window + 1, hop, dtype=np.int64)
    if starts[-1] != n_frames - window:
        starts = np.append(starts, n_frames - window)
    return starts


def split_windows(values: npt.NDArray, window: int, hop: int) -> npt.NDArray:
    """(frames, ...) -> (windows, window, ...); a short take is padded with its last frame."""
    n_frames = len(values)
    starts = window_starts(n_frames, window, hop)
    index = np.minimum(starts[:, None] + np.arange(window)[None, :], n_frames - 1)
    return values[index]


def _crossfade_weights(starts: npt.NDArray[np.int64], window: int, n_frames: int) -> npt.NDArray[np.float64]:
    """(windows, window) weights: a raised-cosine ramp where a window overlaps its neighbour, flat elsewhere."""
    n = len(starts)
    weights = np.ones((n, window))
    t = np.arange(window)
    for w in range(n):  # loops over windows, not frames
        if w > 0:
            overlap = int(starts[w - 1] + window - starts[w])
            if overlap > 0:
                ramp = 0.5 - 0.5 * np.cos(np.pi * (t[:overlap] + 0.5) / overlap)
                weights[w, :overlap] *= ramp
        if w < n - 1:
            overlap = int(starts[w] + window - starts[w + 1])
            if overlap > 0:
                ramp = 0.5 + 0.5 * np.cos(np.pi * (t[:overlap] + 0.5) / overlap)
                weights[w, window - overlap :] *= ramp
    return weights


def blend_windows(windows: npt.NDArray, n_frames: int, hop: int, mean: bool = False) -> npt.NDArray[np.float64]:
    """Inverse of :func:`split_windows`: (windows, window, ...) -> (frames, ...). With ``mean``, each
    frame is the plain average of every window over it (SmoothNet's overlapping windows) instead."""
    n_windows, window = windows.shape[:2]
    starts = window_starts(n_frames, window, hop)
    if len(starts) != n_windows:
        raise ValueError(f"{n_windows} windows do not fit {n_frames} frames (window {window}, hop {hop})")
    if mean:
        return _mean_of_windows(windows, starts, n_frames)
    weights = _crossfade_weights(starts, window, n_frames)
    tail_shape = windows.shape[2:]
    values = windows.reshape(n_windows, window, -1)
    total = np.zeros((n_frames, values.shape[2]))
    weight_sum = np.zeros(n_frames)
    for w, start in enumerate(starts):  # loops over windows, not frames; a short take's padding is dropped
        length = min(window, n_frames - int(start))
        total[start : start + length] += values[w, :length] * weights[w, :length, None]
        weight_sum[start : start + length] += weights[w, :length]
    return (total / weight_sum[:, None]).reshape((n_frames,) + tail_shape)


def _mean_of_windows(windows: npt.NDArray, starts: npt.NDArray[np.int64], n_frames: int) -> npt.NDArray[np.float64]:
    n_windows, window = windows.shape[:2]
    values = windows.reshape(n_windows, window, -1)
    total = np.zeros((n_frames, values.shape[2]))
    count = np.zeros(n_frames)
    for k in range(window):  # loops over a window's frames; the starts are distinct, so no index repeats
        frames = starts + k
        inside = frames < n_frames  # a short take's padding is dropped
        total[frames[inside]] += values[inside, k]
        count[frames[inside]] += 1.0
    return (total / count[:, None]).reshape((n_frames,) + windows.shape[2:])
