"""Finding what the model should treat as missing (pure numpy): spikes and bone-length violations.

Missing keys and NaN keys are found where the keys are read (they are facts of the F-curves);
these two are facts of the joint positions, vectorised over frames.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .jointset import MODEL_PARENTS
from .normalize import bone_lengths
from .rotations import lengths

#: A joint's second difference this many robust standard deviations (1.4826 x the median absolute
#: deviation, per joint over the take) above its median can be a spike.
SPIKE_THRESHOLD = 15.0
#: ... and it must move the joint at least this far from where its neighbours put it (cm).
SPIKE_MIN_JUMP_CM = 3.0
#: A bone this much longer or shorter than at rest (fraction) marks its child joint as missing.
BONE_LENGTH_TOLERANCE = 0.1


def detect_spikes(
    joint_positions: npt.NDArray,  # (frames, joints, 3), NaN where missing
    threshold: float = SPIKE_THRESHOLD,
    min_jump: float = SPIKE_MIN_JUMP_CM,  # in the positions' units
) -> npt.NDArray[np.bool_]:
    """(frames, joints) True on the frames of a spike: a joint that leaves its path for one frame.

    A jump of d at frame f gives second differences d, -2d, d at f - 1, f, f + 1: the middle one
    stands out from the joint's own motion (``threshold``), moves the joint ``min_jump`` or more off
    the line through its neighbours, and its neighbours point the other way with at least a third
    of its size. A foot striking the floor changes velocity once and has no such echo.
    """
    n_frames, n_joints = joint_positions.shape[:2]
    spikes = np.zeros((n_frames, n_joints), dtype=bool)
    if n_frames < 5:
        return spikes
    second = joint_positions[2:] - 2 * joint_positions[1:-1] + joint_positions[:-2]  # row r: frame r + 1
    size = lengths(second)
    seen = np.isfinite(size)
    median = np.zeros(n_joints)
    spread = np.zeros(n_joints)
    full = seen.all(axis=0)  # joints seen throughout: plain medians (nanmedian is much slower)
    if full.any():
        median[full] = np.median(size[:, full], axis=0)
        spread[full] = 1.4826 * np.median(np.abs(size[:, full] - median[full]), axis=0)
    for j in np.flatnonzero(~full & seen.any(axis=0)):  # joints missing in some frames
        values = size[seen[:, j], j]
        median[j] = np.median(values)
        spread[j] = 1.4826 * np.median(np.abs(values - median[j]))
    floor = np.maximum(spread, 1e-9)
    middle = size[1:-1]  # frames 2 .. n - 3, with a neighbour row on each side
    standing_out = (middle - median) / floor > threshold
    far = middle / 2 >= min_jump  # the jump itself is half the middle second difference
    echo = np.ones_like(standing_out)
    for neighbour in (second[:-2], second[2:]):
        dot = np.einsum("fjk,fjk->fj", neighbour, second[1:-1])
        echo &= (dot < 0) & (lengths(neighbour) > middle / 3)
    spikes[2:-2] = np.nan_to_num(standing_out & far & echo).astype(bool)
    return spikes


def bone_length_violations(
    joint_positions: npt.NDArray,  # (frames, joints, 3)
    rest_lengths: npt.NDArray,  # (joints,) distance to the parent at rest
    tolerance: float = BONE_LENGTH_TOLERANCE,
    parents: npt.NDArray[np.int64] = MODEL_PARENTS,
) -> npt.NDArray[np.bool_]:
    """(frames, joints) True where a joint's distance to its parent is off its rest length by more
    than ``tolerance`` (a fraction). The root, and bones with no rest length, are never flagged."""
    rest = np.asarray(rest_lengths, dtype=np.float64)
    checked = (np.asarray(parents) >= 0) & np.isfinite(rest) & (np.nan_to_num(rest) > 0)
    with np.errstate(invalid="ignore"):  # NaN positions or lengths are never violations
        off = np.abs(bone_lengths(joint_positions, parents) - rest) > tolerance * np.where(checked, rest, 0.0)
    return off & checked[None]
