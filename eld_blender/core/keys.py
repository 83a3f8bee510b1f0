"""Reduce Keys: the fewest frames to key so that every model joint stays near the cleaned motion (pure numpy).

The kept keys are written as Bezier keys with their handles set here (at a third of the span to the
neighbouring kept key, along the cleaned curve's slope at the key), so what Blender plays between
them is known here exactly: each channel (a quaternion's or an Euler's components, a location) runs
as the cubic Hermite curve through the two keys with those slopes (handles at thirds make the
Bezier's time linear in its parameter), and a quaternion is normalised before it turns its bone (as
Blender does). The frames
are chosen by refinement, as Ramer-Douglas-Peucker chooses a polyline's points, on the joints
rather than on the curves: start from the first and last frame, play the take from the kept keys,
and in every span between two kept keys where a model joint strays further than the tolerance, keep
the frame where it strays furthest; until no joint strays. A frame plays from the two kept keys
around it alone, so each round measures again only the spans that gained a key, vectorised over
their frames a block at a time (a long take holds a block's poses, not the whole take's).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from .blocks import frame_blocks, map_blocks
from .cleanup import model_joint_positions
from .geometry import mode_to_rotations
from .jointset import ResolvedJointMap
from .skeleton import Skeleton


def slopes_of(values: npt.NDArray) -> npt.NDArray[np.float64]:
    """(frames, ...) each channel's slope per frame at every frame (central differences)."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) < 3:
        return np.gradient(values, axis=0) if len(values) == 2 else np.zeros_like(values)
    return np.gradient(values, axis=0, edge_order=2)


def played_from(
    values: npt.NDArray, slopes: npt.NDArray, kept: npt.NDArray[np.int64], frames: npt.NDArray | None = None
) -> npt.NDArray[np.float64]:
    """(frames, ...) ``values`` played from the frames ``kept`` alone (sorted, first and last
    included): the cubic Hermite curve through each two kept keys with their ``slopes``, which is the
    Bezier curve Blender plays with the handles :func:`key_handles` gives; at ``frames`` only (indices),
    or at every frame."""
    frames = np.arange(len(values)) if frames is None else np.asarray(frames)
    segment = np.clip(np.searchsorted(kept, frames, side="right") - 1, 0, max(len(kept) - 2, 0))
    low, high = kept[segment], kept[np.minimum(segment + 1, len(kept) - 1)]
    span = np.maximum(high - low, 1).astype(np.float64)
    s = np.where(high > low, (frames - low) / span, 0.0)
    shape = (-1,) + (1,) * (values.ndim - 1)
    s, span = s.reshape(shape), span.reshape(shape)
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * values[low] + h10 * span * slopes[low] + h01 * values[high] + h11 * span * slopes[high]


def key_handles(
    times: npt.NDArray, values: npt.NDArray, slopes: npt.NDArray
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(keys, 2) left and right handles of keys at ``times`` (frames) with ``values`` and ``slopes``:
    a third of the way to the neighbouring key (one frame at the ends), along the slope."""
    gaps = np.diff(times)
    before = np.concatenate([[1.0], gaps]) / 3.0 if len(times) > 1 else np.array([1.0 / 3.0])
    after = np.concatenate([gaps, [1.0]]) / 3.0 if len(times) > 1 else np.array([1.0 / 3.0])
    left = np.stack([times - before, values - slopes * before], axis=-1)
    right = np.stack([times + after, values + slopes * after], axis=-1)
    return left, right


#: Most frames played and measured at once: bounds what a long take holds per round.
MEASURE_FRAMES = 4096


#: (frame indices, their channels) -> (frames, joints, 3): the joints a take plays to at those frames.
JointsOf = Callable[[npt.NDArray, npt.NDArray], npt.NDArray]


def kept_frames(
    values: npt.NDArray,  # (frames, channels) what would be keyed on every frame
    joints_of: JointsOf,
    tolerance: float,  # in the units of joints_of's positions
    threads: int = 1,  # blocks measured side by side (0: one per core)
) -> tuple[npt.NDArray[np.bool_], float]:
    """(frames,) the frames to key, and the largest joint error (same units) when only they are.

    A frame plays from the two kept keys around it alone, so each round measures again only the
    frames of the spans that gained a key (the first round, all), a block of frames at a time."""
    n = len(values)
    slopes = slopes_of(values)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    frames = np.arange(n)
    blocks = frame_blocks(n, threads, most=MEASURE_FRAMES)
    target = np.concatenate(map_blocks(lambda block: joints_of(frames[block], values[block]), blocks, threads))
    error = np.empty(n)  # (frames,) the worst joint's distance, for the keys kept so far
    changed = np.ones(n, dtype=bool)  # frames whose span gained a key since they were measured
    while True:
        kept = np.flatnonzero(keep)
        todo = np.flatnonzero(changed)

        def measure(part: slice, kept=kept, todo=todo) -> None:
            block = todo[part]
            played = joints_of(block, played_from(values, slopes, kept, block))
            offsets = np.linalg.norm(played - target[block], axis=-1)
            error[block] = np.nanmax(np.where(np.isfinite(offsets), offsets, 0.0), axis=1)

        map_blocks(measure, frame_blocks(len(todo), threads, most=MEASURE_FRAMES), threads)
        over = error > tolerance
        if not over.any():
            return keep, float(error.max())
        segment = np.searchsorted(kept, frames, side="right") - 1
        score = np.where(over, error, -1.0)
        order = np.lexsort((-score, segment))  # per span, the worst frame first
        worst = order[np.r_[True, segment[order][1:] != segment[order][:-1]]]
        worst = worst[score[worst] > 0]
        keep[worst] = True
        changed = np.isin(segment, segment[worst])


def reduced_keys(
    skeleton: Skeleton,
    rotation_modes: tuple[str, ...],
    rotations: npt.NDArray,  # (frames, bones, 3, 3) the cleaned local rotations (the bones not written as they are)
    translations: npt.NDArray,  # (frames, bones, 3) the cleaned local translations
    rotation_values: dict[int, npt.NDArray],  # bone -> (frames, 3 or 4) the values to key, in its rotation mode
    location_bones: list[int],  # the bones whose location is keyed
    joint_map: ResolvedJointMap,
    root_matrix: npt.NDArray | None,
    tolerance: float,  # world units
    threads: int = 1,  # blocks of frames measured side by side (0: one per core)
) -> tuple[npt.NDArray[np.bool_], float]:
    """(frames,) the frames to key on every written curve, and the largest model-joint error (world
    units) of the take played from them."""
    bones = list(rotation_values)
    widths = [rotation_values[k].shape[1] for k in bones]
    columns = [rotation_values[k] for k in bones] + [translations[:, k] for k in location_bones]
    values = np.concatenate(columns, axis=1).astype(np.float64)
    starts = np.cumsum([0] + widths)

    def joints_of(frames: npt.NDArray, played: npt.NDArray) -> npt.NDArray:
        rot = np.array(rotations[frames], dtype=np.float64)  # the written bones' columns replaced
        trans = np.array(translations[frames], dtype=np.float64)
        for i, k in enumerate(bones):
            rot[:, k] = mode_to_rotations(played[:, starts[i] : starts[i + 1]], rotation_modes[k])
        for i, k in enumerate(location_bones):
            trans[:, k] = played[:, starts[-1] + 3 * i : starts[-1] + 3 * i + 3]
        return model_joint_positions(skeleton, rot, trans, joint_map, root_matrix)

    return kept_frames(values, joints_of, tolerance, threads)
