"""Finding what the model should treat as missing (pure numpy): spikes and bone-length violations;
and how much jitter a take has, which decides how much of the model's result it takes.

Missing keys and NaN keys are found where the keys are read (they are facts of the F-curves);
these are facts of the joint positions, vectorised over frames.
"""

from __future__ import annotations

from math import comb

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
#: The jitter estimate's difference order: high enough that motion at 24 fps barely shows in it.
JITTER_DIFFERENCE_ORDER = 8
#: Below this much estimated jitter (cm, the take's median joint) the take is left as it is, above
#: it plus JITTER_GATE_WIDTH_CM the model's result is taken whole, in between a share of it. It
#: rises below 30 fps, where motion itself shows in the estimate (chosen on the training and
#: validation takes: docs/RESULTS.md, "Do no harm").
JITTER_GATE_CM = 0.18
JITTER_GATE_WIDTH_CM = 0.1
#: The same for the jitter of the model's correction (the take minus the model's result): a take
#: with jitter in it gets a correction that is mostly that jitter, while a take already cleaned
#: (or clean) gets one that reshapes its motion, with little jitter in it, at every rate (chosen
#: on the training and validation takes: docs/RESULTS.md, "Do no harm").
CORRECTION_GATE_CM = 0.25
CORRECTION_GATE_WIDTH_CM = 0.1


def column_medians(values: npt.NDArray) -> npt.NDArray[np.float64]:
    """(columns,) the median of each column's finite values, NaN for a column with none. Columns
    seen throughout take one plain median (nanmedian is much slower); the rest loop over columns."""
    seen = np.isfinite(values)
    out = np.full(values.shape[1], np.nan)
    full = seen.all(axis=0)
    if len(values) and full.any():
        out[full] = np.median(values[:, full], axis=0)
    for j in np.flatnonzero(~full & seen.any(axis=0)):
        out[j] = np.median(values[seen[:, j], j])
    return out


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
    median = np.nan_to_num(column_medians(size))
    spread = 1.4826 * np.nan_to_num(column_medians(np.abs(size - median)))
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


def jitter_cm(joint_positions: npt.NDArray, cm_per_unit: float = 1.0) -> npt.NDArray[np.float64]:
    """(joints,) estimated jitter per joint, cm per coordinate, NaN where too little is seen.

    White noise of sigma per coordinate gives k-th differences of variance C(2k, k) sigma^2, while
    smooth motion shrinks with each difference; the median over frames keeps spikes and bursts of
    fast motion out of it (the median of a chi-square with 3 degrees of freedom is 2.366)."""
    k = JITTER_DIFFERENCE_ORDER
    differences = np.diff(np.asarray(joint_positions, dtype=np.float64), n=k, axis=0)
    squared = np.sum(differences**2, axis=-1)  # (frames - k, joints), NaN next to missing frames
    return np.sqrt(column_medians(squared) / (comb(2 * k, k) * 2.366)) * cm_per_unit


def jitter_gate(jitter_per_joint_cm: npt.NDArray, fps: float) -> float:
    """The share of the model's correction a take gets, 0 to 1, from its estimated jitter: 0 for a
    take with nothing to remove, 1 for a noisy one (1 where the jitter cannot be estimated)."""
    return _gate(jitter_per_joint_cm, JITTER_GATE_CM * max(1.0, (30.0 / fps) ** 3), JITTER_GATE_WIDTH_CM)


def correction_gate(correction_jitter_per_joint_cm: npt.NDArray) -> float:
    """The share of the model's correction a take gets, 0 to 1, from the jitter in that correction
    (:func:`jitter_cm` of the take minus the model's result): 0 where the correction holds no
    jitter to remove (1 where it cannot be estimated)."""
    return _gate(correction_jitter_per_joint_cm, CORRECTION_GATE_CM, CORRECTION_GATE_WIDTH_CM)


def _gate(per_joint_cm: npt.NDArray, low: float, width: float) -> float:
    """0 below ``low`` (the median of the finite values), 1 from ``low + width``, linear between; 1
    where nothing is finite."""
    seen = np.asarray(per_joint_cm, dtype=np.float64)
    seen = seen[np.isfinite(seen)]
    if not len(seen):
        return 1.0
    return float(np.clip((np.median(seen) - low) / width, 0.0, 1.0))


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
