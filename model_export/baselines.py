"""Classical baselines, with scipy: zero-phase Butterworth, Savitzky-Golay, Gaussian smoothing,
PCHIP and cubic-spline gap filling, SVT low-rank matrix completion, and a kinematic fill of a lost
knee (two bones of known length between the seen hip and ankle).

Every method maps (frames, joints, 3) positions with NaN for missing joints to a full
(frames, joints, 3) estimate. Smoothers fill gaps linearly first.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
from scipy.interpolate import CubicSpline, PchipInterpolator
from scipy.ndimage import gaussian_filter1d
from scipy.signal import butter, savgol_filter, sosfiltfilt

from eld_blender.core.geometry import body_facing, hip_ankle_frame
from eld_blender.core.jointset import MODEL_JOINTS, MODEL_PARENTS
from eld_blender.core.pipeline import fill_missing


def _known(positions: npt.NDArray) -> npt.NDArray[np.bool_]:
    return np.all(np.isfinite(positions), axis=-1)


def linear_fill(positions: npt.NDArray) -> npt.NDArray:
    """Gaps filled linearly in time; a joint missing in every frame (the paper's 120-frame gap in
    120-frame segments) is put on its parent, the only place a classical method can know."""
    out = fill_missing(positions, ~_known(positions), "interpolate")
    for j in range(out.shape[1]):  # parents come first, so a chain of missing joints collapses upwards
        if not np.isfinite(out[:, j]).all():
            out[:, j] = out[:, MODEL_PARENTS[j]]
    return out


def _interp_fill(positions: npt.NDArray, interpolator) -> npt.NDArray:
    out = linear_fill(positions)  # also covers joints with too few known frames
    known = _known(positions)
    frames = np.arange(len(positions))
    for j in range(positions.shape[1]):
        if known[:, j].all() or known[:, j].sum() < 4:
            continue
        f = interpolator(frames[known[:, j]], positions[known[:, j], j], axis=0)
        inside = (frames >= frames[known[:, j]][0]) & (frames <= frames[known[:, j]][-1])
        out[inside & ~known[:, j], j] = f(frames[inside & ~known[:, j]])
    return out


def pchip_fill(positions: npt.NDArray) -> npt.NDArray:
    return _interp_fill(positions, PchipInterpolator)


def spline_fill(positions: npt.NDArray) -> npt.NDArray:
    return _interp_fill(positions, CubicSpline)


def butterworth(positions: npt.NDArray, cutoff_hz: float, fps: float = 120.0, order: int = 4) -> npt.NDArray:
    sos = butter(order, cutoff_hz, btype="low", fs=fps, output="sos")
    filled = linear_fill(positions)
    if len(filled) <= 3 * (2 * order + 1):
        return filled
    return sosfiltfilt(sos, filled, axis=0)


def savitzky_golay(positions: npt.NDArray, window: int, order: int = 3) -> npt.NDArray:
    filled = linear_fill(positions)
    window = min(window, len(filled) - (1 - len(filled) % 2))
    if window <= order:
        return filled
    return savgol_filter(filled, window, order, axis=0, mode="interp")


def gaussian(positions: npt.NDArray, sigma_frames: float) -> npt.NDArray:
    return gaussian_filter1d(linear_fill(positions), sigma_frames, axis=0, mode="nearest")


def svt_complete(positions: npt.NDArray, tau_fraction: float, iterations: int = 60) -> npt.NDArray:
    """Singular value thresholding (Cai, Candes, Shen 2010) on the (frames, 3J) matrix: the low-rank
    estimate keeps the known entries close, thresholding singular values at ``tau_fraction`` of the
    largest one. Columns are centred first; the result is also a denoiser for jittered entries."""
    frames = len(positions)
    matrix = positions.reshape(frames, -1)
    known = np.isfinite(matrix)
    start = linear_fill(positions).reshape(frames, -1)
    mean = start.mean(axis=0)
    observed = np.where(known, matrix - mean, 0.0)
    estimate = start - mean
    tau = tau_fraction * np.linalg.svd(estimate, compute_uv=False)[0]
    for _ in range(iterations):
        u, s, vt = np.linalg.svd(np.where(known, observed, estimate), full_matrices=False)
        estimate = (u * np.maximum(s - tau, 0.0)) @ vt
    return (estimate + mean).reshape(positions.shape)


#: (hip, knee, ankle, toe) of each leg
LEGS = tuple(
    tuple(MODEL_JOINTS.index(f"{side}{name}") for name in ("Thigh", "Shin", "Foot", "Foot_end")) for side in "lr"
)


def kinematic_fill(positions: npt.NDArray, rest_lengths: npt.NDArray, sigma_frames: float) -> npt.NDArray:
    """The take smoothed (:func:`gaussian`), then a knee lost where its hip and ankle are seen put
    where two bones of the rest lengths put it: on the circle the thigh and shin allow, turned about
    the hip-ankle axis as it was in the nearest frames where it was seen (the swivel angle
    interpolated across the gap), or, where it was never seen, bent the way the body faces (better
    than the plane of hip, ankle and toe, which a running foot turns: docs/RESULTS.md). A leg
    stretched beyond its length keeps the knee on the straight line."""
    out = gaussian(positions, sigma_frames) if sigma_frames > 0 else linear_fill(positions)
    known = _known(positions)
    frames = np.arange(len(positions))
    facing = body_facing(out)
    for hip, knee, ankle, _toe in LEGS:
        lost = ~known[:, knee] & known[:, hip] & known[:, ankle]
        thigh, shin = float(rest_lengths[knee]), float(rest_lengths[ankle])
        if not lost.any() or not (thigh > 0 and shin > 0):
            continue
        reach, forward, side, _ = hip_ankle_frame(out, hip, ankle, facing)
        u = (out[:, ankle] - out[:, hip]) / np.maximum(reach, 1e-9)[:, None]
        swivel = np.zeros(len(positions))
        seen = known[:, knee]
        if seen.any():  # the knee's angle about the hip-ankle axis where it is seen, carried across gaps
            offset = out[:, knee] - out[:, hip]
            angle = np.unwrap(np.arctan2(np.sum(offset * side, -1), np.sum(offset * forward, -1))[seen])
            swivel = np.interp(frames, frames[seen], angle)
        along = np.clip((thigh**2 - shin**2 + reach**2) / (2.0 * np.maximum(reach, 1e-9)), -thigh, thigh)
        radius = np.sqrt(np.maximum(thigh**2 - along**2, 0.0))
        bend = np.cos(swivel)[:, None] * forward + np.sin(swivel)[:, None] * side
        placed = out[:, hip] + along[:, None] * u + radius[:, None] * bend
        out[lost, knee] = placed[lost]
    return out


#: name -> (function, {parameter: grid}) searched once on the validation subjects
METHODS: dict[str, tuple[Callable, dict[str, list]]] = {
    "butterworth": (butterworth, {"cutoff_hz": [0.5, 0.75, 1, 1.5, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20]}),
    "savgol": (savitzky_golay, {"window": [5, 7, 11, 15, 21, 31, 41, 61, 81, 121, 161, 241]}),
    "gaussian": (gaussian, {"sigma_frames": [0.5, 1, 1.5, 2, 3, 4, 6, 8, 12, 16, 24, 32]}),
    "pchip": (pchip_fill, {}),
    "spline": (spline_fill, {}),
    "svt": (svt_complete, {"tau_fraction": [0.001, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32]}),
    "kinematic": (kinematic_fill, {"sigma_frames": [0, 0.5, 1, 1.5, 2, 3, 4, 6, 8, 12]}),
}
#: Methods told the take's rest bone lengths (as the add-on is), and those scored only where what they
#: are for happens: the kinematic fill on the gap protocols (elsewhere it is the Gaussian smoother).
TAKES_REST_LENGTHS = {"kinematic"}
PROTOCOL_KINDS = {"kinematic": {"gap"}}


def methods_for(kind: str) -> list[str]:
    """The baselines run on a protocol of this kind ("snr", "gap", "jitter_cm", ...)."""
    return [name for name in METHODS if kind in PROTOCOL_KINDS.get(name, {kind})]


def run_baseline(name: str, positions: npt.NDArray, params: dict, fps: float, rest_lengths: npt.NDArray) -> npt.NDArray:
    """One baseline with its tuned ``params``, told the rate or the rest bone lengths where it uses them."""
    function, _ = METHODS[name]
    extra = (
        {"fps": fps} if name == "butterworth" else {"rest_lengths": rest_lengths} if name in TAKES_REST_LENGTHS else {}
    )
    return function(positions, **params, **extra)
