"""The denoising pipeline shared by training, evaluation and the add-on (pure numpy).

Positions come in Y-up, in cm, as (frames, 22, 3) model joints, NaN where a joint is missing.
For each window of ``window`` frames (hop ``hop``):

1. missing coordinates are filled: ``"zero"`` puts the paper's 0 in root-relative model space
   (M ⊙ X); ``"interpolate"`` fills each gap linearly in time from its ends (held at the take's ends);
   ``"chain"`` does the same to each joint's offset from its parent, parents first, so that a lost
   joint is carried along with the body (a knee lost to the take's end walks on with the hip);
   with ``knee_prior`` on, a knee seen in no frame is put where its bones reach from the hip and
   ankle, bent the way the body faces (:func:`~.geometry.place_unseen_knees`);
2. coordinates become root-relative and size-normalised (:class:`~.normalize.ModelSpace`);
3. with ``heading`` on, each window is turned about the vertical so that the hips face +Z on
   average over it, and turned back after the model;
4. with ``mask_input`` on, one 0/1 channel per joint says which joints were missing; with
   ``rate_input`` on, one more channel holds the take's frame rate (:func:`~.rates.rate_channel`);
5. the model maps each window to root-relative coordinates; windows are cross-faded back (or, with
   ``blend="mean"``, averaged).

With ``root_track`` off, the root's own trajectory is carried through from the (filled) input. With
it on, the root joint's channels (always 0 in root-relative coordinates) carry instead the root's
path relative to the window's mean root position, and the model returns it cleaned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .blocks import frame_blocks, map_blocks
from .geometry import place_unseen_knees
from .jointset import MODEL_JOINTS, MODEL_PARENTS, ROOT_JOINT
from .normalize import DEFAULT_COORDINATE_SCALE_CM, ModelSpace
from .rates import UPSAMPLE_BELOW_FPS, rate_channel, upsample_by
from .rotations import finite_points
from .windowing import blend_windows, split_windows

LEFT_HIP = MODEL_JOINTS.index("lThigh")
RIGHT_HIP = MODEL_JOINTS.index("rThigh")
FILL_MODES = ("zero", "interpolate", "chain")
#: "crossfade": overlapping windows cross-faded (windowing.blend_windows); "mean": each frame the
#: average of every window over it, as SmoothNet's windows at every frame are
BLEND_MODES = ("crossfade", "mean")
UPSAMPLE_FACTOR = 2
#: A lost bone whose ends point further apart than this (degrees) is turned through its gap, not
#: filled on the straight line (which shrinks it by up to a third and more past it): the fill the
#: model learnt from below it, a solver's spin held its length above it.
TURN_FILL_DEG = 60.0
#: ... a long one in blocks of this many of its frames, each with this many more either side for
#: context (over a window at the doubled rate): its doubled frames and windows are held a block at a time.
UPSAMPLE_BLOCK_FRAMES = 20_000
UPSAMPLE_MARGIN_FRAMES = 64
#: Most windows in one model run: small batches keep a run's activations in the core's cache, and
#: are faster per window than large ones (docs/RESULTS.md, "Inference batch").
BATCH_WINDOWS = 12


@dataclass(frozen=True)
class PipelineSettings:
    """What a model expects of its input; stored in, and read back from, the model's metadata."""

    window: int = 120
    hop: int = 100  # inference windows start every hop frames (see model_export/export.py)
    fps: float = 120.0  # the model's base rate; with rate_input the take's own rate is an input
    coordinate_scale_cm: float = DEFAULT_COORDINATE_SCALE_CM
    fill: str = "zero"
    mask_input: bool = False
    heading: bool = False
    root_track: bool = False
    rate_input: bool = False
    blend: str = "crossfade"  # one of BLEND_MODES
    # a knee seen in no frame goes in where its thigh and shin, of the reference body's lengths, put
    # it bent the way the body faces (geometry.place_unseen_knees), still marked missing, not at 0
    knee_prior: bool = False
    joint_names: tuple[str, ...] = MODEL_JOINTS
    parents: tuple[int, ...] = tuple(int(p) for p in MODEL_PARENTS)
    reference_bone_lengths_cm: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.fill not in FILL_MODES:
            raise ValueError(f"fill must be one of {FILL_MODES}")
        if self.blend not in BLEND_MODES:
            raise ValueError(f"blend must be one of {BLEND_MODES}")


def fill_missing(joint_positions: npt.NDArray, missing_mask: npt.NDArray[np.bool_], mode: str) -> npt.NDArray:
    """Positions with missing joints filled in time: ``"interpolate"`` interpolates the world position,
    ``"chain"`` the offset from the (filled) parent, held at the take's ends. ``"zero"`` leaves them
    NaN, except the root, which every mode interpolates (it anchors the root-relative frame). A joint
    seen in no frame stays NaN."""
    if mode not in FILL_MODES:
        raise ValueError(f"fill must be one of {FILL_MODES}, not {mode!r}")
    # a joint-major copy (joints, frames, 3): each joint's frames contiguous
    out = np.array(np.swapaxes(joint_positions, 0, 1), dtype=np.float64, order="C")
    unseen = np.swapaxes(np.asarray(missing_mask, dtype=bool), 0, 1)
    out[unseen] = np.nan
    joints = range(out.shape[0]) if mode != "zero" else [ROOT_JOINT]
    frames = np.arange(out.shape[1])
    usable = ~unseen & finite_points(out)  # (joints, frames)
    for j in joints:  # loops over joints (parents before children), vectorised over frames
        known = usable[j]
        if known.all():
            continue
        if not known.any():
            if j == ROOT_JOINT:
                raise ValueError("the root joint is missing in every frame")
            continue
        parent = int(MODEL_PARENTS[j]) if mode == "chain" and j != ROOT_JOINT else -1
        if parent >= 0 and np.isfinite(out[parent]).all():
            out[j] = turned_between(out[j] - out[parent], known) + out[parent]
            continue
        for axis in range(3):
            out[j, :, axis] = np.interp(frames, frames[known], out[j, known, axis])
    return np.ascontiguousarray(np.swapaxes(out, 0, 1))


def turned_between(offsets: npt.NDArray, known: npt.NDArray[np.bool_]) -> npt.NDArray[np.float64]:
    """(frames, 3) ``offsets`` from a parent with the unknown frames filled from the known ones either
    side, on the straight line between them; held beyond the first and last known frame. Where the
    two ends point more than TURN_FILL_DEG apart the direction is turned between them instead (slerp,
    the length in proportion): such a bone keeps its length instead of shrinking through its parent,
    as the line would take it. Straight where an end has no direction (zero length) or the two point
    opposite ways."""
    offsets = np.asarray(offsets, dtype=np.float64)
    frames = np.flatnonzero(~known)  # only the unknown frames are worked out
    seen = np.flatnonzero(known)
    before = seen[np.clip(np.searchsorted(seen, frames, side="right") - 1, 0, len(seen) - 1)]
    after = seen[np.clip(np.searchsorted(seen, frames, side="left"), 0, len(seen) - 1)]
    t = np.where(after > before, (frames - before) / np.maximum(after - before, 1), 0.0)[:, None]
    start, end = offsets[before], offsets[after]
    start_length, end_length = (np.linalg.norm(v, axis=-1, keepdims=True) for v in (start, end))
    with np.errstate(invalid="ignore", divide="ignore"):
        start_dir, end_dir = start / start_length, end / end_length
        angle = np.arccos(np.clip(np.sum(start_dir * end_dir, axis=-1, keepdims=True), -1.0, 1.0))
        sine = np.sin(angle)
        turned = (np.sin((1 - t) * angle) * start_dir + np.sin(t * angle) * end_dir) / sine
        turned *= (1 - t) * start_length + t * end_length
    straight = (1 - t) * start + t * end
    usable = (angle > np.radians(TURN_FILL_DEG)) & (sine > 1e-3) & (start_length > 1e-9) & (end_length > 1e-9)
    out = offsets.copy()
    out[frames] = np.where(usable, turned, straight)
    return out


def heading_yaw(joint_positions: npt.NDArray) -> float:
    """Yaw (radians, about +Y) that turns the mean hip line's normal onto +Z."""
    across_frames = joint_positions[:, LEFT_HIP] - joint_positions[:, RIGHT_HIP]
    seen = finite_points(across_frames)
    if not seen.any():
        return 0.0
    return _yaw_of(across_frames[seen].mean(axis=0))


def heading_yaws(windows: npt.NDArray) -> npt.NDArray[np.float64]:
    """(windows,) :func:`heading_yaw` of each (windows, frames, joints, 3) window, at once where
    every frame sees both hips (the usual case)."""
    across_frames = windows[:, :, LEFT_HIP] - windows[:, :, RIGHT_HIP]  # (windows, frames, 3)
    whole = np.all(np.isfinite(across_frames), axis=(1, 2))
    yaws = np.array([_yaw_of(across) for across in across_frames[whole].mean(axis=1)])
    out = np.empty(len(windows))
    out[whole] = yaws if len(yaws) else 0.0
    out[~whole] = [heading_yaw(w) for w in windows[~whole]]  # loops over windows with missing hips
    return out


def _yaw_of(across: npt.NDArray) -> float:
    # facing = across x up (left hip minus right hip points to the subject's left; Y is up)
    facing_x, facing_z = -across[2], across[0]
    if not np.isfinite(facing_x + facing_z) or np.hypot(facing_x, facing_z) < 1e-9:
        return 0.0
    return float(np.arctan2(facing_x, facing_z))


def yaw_matrix(yaw: npt.NDArray | float) -> npt.NDArray:
    """(...,) yaw -> (..., 3, 3) rotation about +Y by -yaw (turns a heading of ``yaw`` onto +Z)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.zeros(yaw.shape + (3, 3))
    m[..., 0, 0], m[..., 0, 2], m[..., 1, 1], m[..., 2, 0], m[..., 2, 2] = c, -s, 1.0, s, c
    return m


@dataclass(frozen=True)
class WindowFrames:
    """What :func:`window_outputs_to_positions` needs to undo :func:`window_inputs`."""

    root: npt.NDArray[np.float64]  # (frames, 3) the filled input root, cm
    turns: npt.NDArray[np.float64]  # (windows, 3, 3) heading turns
    centres: npt.NDArray[np.float64]  # (windows, 3) mean input root per window, cm


def window_inputs(
    joint_positions: npt.NDArray,  # (frames, joints, 3), NaN where missing
    missing_mask: npt.NDArray[np.bool_],  # (frames, joints)
    settings: PipelineSettings,
    body_scale: float = 1.0,
    fps: float | None = None,  # the take's rate (None: the model's own)
) -> tuple[npt.NDArray[np.float32], WindowFrames]:
    """Model inputs (windows, window, channels) float32, and the frames to undo them with."""
    missing = missing_mask | ~finite_points(joint_positions)
    filled = fill_missing(joint_positions, missing, settings.fill)
    if settings.knee_prior and settings.reference_bone_lengths_cm:
        filled = place_unseen_knees(filled, body_scale * np.asarray(settings.reference_bone_lengths_cm))
    scale_cm = body_scale * settings.coordinate_scale_cm
    space = ModelSpace(body_scale=body_scale, coordinate_scale_cm=settings.coordinate_scale_cm)
    values, root = space.to_model(filled)
    relative = values.reshape(len(filled), -1, 3).astype(np.float64)
    windows = split_windows(relative, settings.window, settings.hop)  # (W, T, J, 3), NaN where unfilled
    root_windows = split_windows(root, settings.window, settings.hop)  # (W, T, 3)
    centres = root_windows.mean(axis=1)
    if settings.root_track:
        windows[:, :, ROOT_JOINT] = (root_windows - centres[:, None]) / scale_cm
    if settings.heading:
        yaws = heading_yaws(windows)  # missing hips do not count
        turns = yaw_matrix(yaws)
        windows = (windows.reshape(len(windows), -1, 3) @ np.swapaxes(turns, -1, -2)).reshape(windows.shape)
    else:
        turns = np.broadcast_to(np.eye(3), (len(windows), 3, 3)).copy()
    n_windows, n_values = len(windows), windows.shape[2] * 3
    n_mask = missing.shape[1] if settings.mask_input else 0
    n_channels = n_values + n_mask + (1 if settings.rate_input else 0)
    inputs = np.empty((n_windows, settings.window, n_channels), dtype=np.float32)  # written once, in place
    inputs[..., :n_values] = windows.reshape(n_windows, settings.window, n_values)
    values_part = inputs[..., :n_values]
    np.copyto(values_part, 0.0, where=~np.isfinite(values_part))  # "zero" fill: the paper's M ⊙ X
    if settings.mask_input:
        inputs[..., n_values : n_values + n_mask] = split_windows(
            missing.astype(np.float32), settings.window, settings.hop
        )
    if settings.rate_input:
        inputs[..., -1] = rate_channel(settings.fps if fps is None else fps, settings.fps)
    return inputs, WindowFrames(root, turns, centres)


def window_outputs_to_positions(
    outputs: npt.NDArray,  # (windows, window, 3 * joints) model outputs
    frames: WindowFrames,
    settings: PipelineSettings,
    body_scale: float = 1.0,
) -> npt.NDArray[np.float64]:
    """Model outputs back to world positions (frames, joints, 3) in cm, windows cross-faded (or averaged)."""
    n_windows, window = outputs.shape[:2]
    n_frames = len(frames.root)
    scale_cm = body_scale * settings.coordinate_scale_cm
    mean = settings.blend == "mean"
    relative = np.asarray(outputs, dtype=np.float64).reshape(n_windows, window, -1, 3)
    relative = (relative.reshape(n_windows, -1, 3) @ frames.turns).reshape(relative.shape)  # turn back
    root = frames.root
    if settings.root_track:
        root_windows = relative[:, :, ROOT_JOINT] * scale_cm + frames.centres[:, None]
        root = blend_windows(root_windows, n_frames, settings.hop, mean)
        relative[:, :, ROOT_JOINT] = 0.0
    blended = blend_windows(relative.reshape(n_windows, window, -1), n_frames, settings.hop, mean)
    space = ModelSpace(body_scale=body_scale, coordinate_scale_cm=settings.coordinate_scale_cm)
    return space.from_model(blended, root)


def denoise_positions(
    joint_positions: npt.NDArray,
    missing_mask: npt.NDArray[np.bool_],
    run_model: Callable[[npt.NDArray[np.float32]], npt.NDArray],
    settings: PipelineSettings,
    body_scale: float = 1.0,
    batch_windows: int = BATCH_WINDOWS,
    threads: int = 1,
    fps: float | None = None,  # the take's rate (None: the model's own)
) -> npt.NDArray[np.float64]:
    """The whole pipeline: ``run_model`` maps (batch, window, channels) float32 to (batch, window, 3J).
    Batches of at most ``batch_windows`` windows go to ``run_model`` from up to ``threads`` threads
    at once (0: one per core)."""
    fps = settings.fps if fps is None else float(fps)
    n_frames = len(joint_positions)
    if settings.rate_input and fps < UPSAMPLE_BELOW_FPS and n_frames > 1:
        out = np.empty((n_frames, *np.shape(joint_positions)[1:]))
        for start in range(0, n_frames, UPSAMPLE_BLOCK_FRAMES):  # loops over blocks of a long take
            stop = min(n_frames, start + UPSAMPLE_BLOCK_FRAMES)
            first, last = max(0, start - UPSAMPLE_MARGIN_FRAMES), min(n_frames, stop + UPSAMPLE_MARGIN_FRAMES)
            up, up_missing = upsample(joint_positions[first:last], missing_mask[first:last], UPSAMPLE_FACTOR)
            cleaned = _denoise_windows(
                up, up_missing, run_model, settings, body_scale, batch_windows, threads, fps * UPSAMPLE_FACTOR
            )
            out[start:stop] = cleaned[::UPSAMPLE_FACTOR][start - first : stop - first]
        return out
    return _denoise_windows(joint_positions, missing_mask, run_model, settings, body_scale, batch_windows, threads, fps)


def _denoise_windows(joint_positions, missing_mask, run_model, settings, body_scale, batch_windows, threads, fps):
    inputs, frames = window_inputs(joint_positions, missing_mask, settings, body_scale, fps)
    # Each run holds only its own batch's activations: one per core, however many cores.
    batches = frame_blocks(len(inputs), threads, most=batch_windows, fewest=1, limit=0)
    outputs = np.concatenate(map_blocks(lambda batch: np.asarray(run_model(inputs[batch])), batches, threads, limit=0))
    return window_outputs_to_positions(outputs, frames, settings, body_scale)


def upsample(
    joint_positions: npt.NDArray, missing_mask: npt.NDArray[np.bool_], factor: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """The take at ``factor`` times its rate, (1 + (frames - 1) * factor, joints, 3): its own frames
    every ``factor``-th, those between by Catmull-Rom over the gap-filled take; a frame between two
    is missing where either of them is (NaN)."""
    missing = missing_mask | ~finite_points(joint_positions)
    filled = fill_missing(joint_positions, missing, "interpolate")
    filled = np.where(np.isfinite(filled), filled, 0.0)  # a joint never seen: missing throughout
    t = np.arange((len(filled) - 1) * factor + 1) / factor
    below = np.floor(t).astype(int)
    lost = missing[below] | missing[np.minimum(np.ceil(t).astype(int), len(missing) - 1)]
    up = upsample_by(filled, factor)
    up[lost] = np.nan
    return up, lost
