"""Finding what the model should treat as missing (pure numpy): spikes and bone-length violations;
and how much jitter a take has, which decides how much of the model's result it takes.

Missing keys and NaN keys are found where the keys are read (they are facts of the F-curves);
these are facts of the joint positions, vectorised over frames.
"""

from __future__ import annotations

import warnings
from math import comb

import numpy as np
import numpy.typing as npt

from .jointset import LIMBS, MODEL_JOINTS, MODEL_PARENTS
from .normalize import bone_lengths
from .rotations import lengths, squared_lengths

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
        out[full] = last_axis_medians(values[:, full].T)
    for j in np.flatnonzero(~full & seen.any(axis=0)):
        out[j] = np.median(values[seen[:, j], j])
    return out


def last_axis_medians(values: npt.NDArray) -> npt.NDArray[np.float64]:
    """(...,) the median over the last axis of ``values`` (..., n) without NaN, n > 0, as float64: as
    ``np.median`` of float64 values, the same numbers, about 4x faster (one partition of a contiguous
    copy instead of two, strided)."""
    rows = np.array(values, dtype=np.float64, order="C")  # a copy, partitioned in place
    n = rows.shape[-1]
    middle = n // 2
    rows.partition(middle, axis=-1)
    upper = rows[..., middle]
    if n % 2:
        return upper
    return (rows[..., :middle].max(axis=-1) + upper) / 2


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
    middle = size[1:-1]  # frames 2 .. n - 3, with a neighbour row on each side
    with np.errstate(invalid="ignore"):
        candidate = middle / 2 >= min_jump  # the jump itself is half the middle second difference
        for neighbour in (second[:-2], second[2:]):
            dot = np.einsum("fjk,fjk->fj", neighbour, second[1:-1])
            candidate &= (dot < 0) & (lengths(neighbour) > middle / 3)
    columns = np.flatnonzero(candidate.any(axis=0))  # the medians, most of the time: only where needed
    if len(columns):
        median = np.nan_to_num(column_medians(size[:, columns]))
        floor = np.maximum(1.4826 * np.nan_to_num(column_medians(np.abs(size[:, columns] - median))), 1e-9)
        with np.errstate(invalid="ignore"):
            spikes[2:-2, columns] = candidate[:, columns] & ((middle[:, columns] - median) / floor > threshold)
    return spikes


def jitter_cm(joint_positions: npt.NDArray, cm_per_unit: float = 1.0) -> npt.NDArray[np.float64]:
    """(joints,) estimated jitter per joint, cm per coordinate, NaN where too little is seen.

    White noise of sigma per coordinate gives k-th differences of variance C(2k, k) sigma^2, while
    smooth motion shrinks with each difference; the median over frames keeps spikes and bursts of
    fast motion out of it (the median of a chi-square with 3 degrees of freedom is 2.366)."""
    return _sigma_cm(column_medians(_squared_differences(joint_positions)), cm_per_unit)


def _squared_differences(joint_positions: npt.NDArray) -> npt.NDArray[np.float64]:
    """(frames - k, joints) the squared JITTER_DIFFERENCE_ORDER-th differences, NaN next to missing frames."""
    differences = np.diff(np.asarray(joint_positions, dtype=np.float64), n=JITTER_DIFFERENCE_ORDER, axis=0)
    return squared_lengths(differences)


def _sigma_cm(median_squared: npt.NDArray, cm_per_unit: float) -> npt.NDArray[np.float64]:
    """Jitter (cm per coordinate) from the median of :func:`_squared_differences`."""
    k = JITTER_DIFFERENCE_ORDER
    return np.sqrt(median_squared / (comb(2 * k, k) * 2.366)) * cm_per_unit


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


# Faults: what a body cannot do. Each finder returns (frames, 22) True on the frames and joints of
# a fault, which go in as missing for the model to fill (docs/RESULTS.md, "Faults", has the speeds
# and turns measured on the training and validation takes that set these limits).

#: A joint faster than this (m/s) is no motion: above every joint of the training and validation
#: takes at every rate, below the dance takes' solver spins.
FAULT_SPEED_MPS = 25.0
#: ... and it must stand out from the joint's own steps over the take by this many robust deviations
#: (as a spike does): in a take jittered all over, no one step is a fault.
FAULT_THRESHOLD = 15.0
#: A bone turning faster than this (degrees a second) while it keeps its length is a solver flip ...
SPIN_LIMIT_DEG_S = 3600.0
#: ... or more than this in one frame (at low rates a real fast turn fills much of a frame).
SPIN_LIMIT_MAX_DEG = 75.0
#: ... and moves the joint at least this far (cm).
SPIN_MIN_CM = 5.0
#: A step is a fault only if larger than this many times the joint's jitter about it (local_jitter_cm,
#: over blocks of JITTER_BLOCK_S): in a take jittered this much, what a fault would move is lost in the noise.
FAULT_NOISE_MULTIPLE = 10.0
JITTER_BLOCK_S = 0.5
#: A swap: the left and right limb are each nearer where the other was a frame before than this
#: share of how far they moved, and moved at least SWAP_MIN_CM between them.
SWAP_RATIO = 0.5
SWAP_MIN_CM = 20.0
#: A jump: one joint's step off its path (its velocity against the mean of its neighbours') of at
#: least JUMP_MIN_CM and JUMP_THRESHOLD robust deviations, at most JUMP_SHARED of it taken by its
#: parent or children, undone within JUMP_MOST_FRAMES frames by a step back that leaves at most
#: JUMP_RETURN of it. Below JUMP_FULL_FPS the least step grows in proportion to the frame time
#: (real motion's steps grow with it).
JUMP_MIN_CM = 5.0
JUMP_FULL_FPS = 60.0
JUMP_THRESHOLD = 8.0
JUMP_SHARED = 0.5
JUMP_RETURN = 0.5
JUMP_MOST_FRAMES = 12
#: A step that stretches the joint's bones (to its parent or a child) by at least JUMP_STRETCH_CM and
#: JUMP_STRETCH_NOISE times their local change (the median over blocks of JITTER_BLOCK_S), standing
#: JUMP_THRESHOLD robust deviations above its own, needs only JUMP_MIN_CM at any rate: motion turns
#: bones and does not stretch them, so this holds at 24 fps as at 120, where fast motion's steps hide
#: a jump's (chosen on the training and validation subjects: docs/RESULTS.md, "Jumps at low rates").
JUMP_STRETCH_CM = 4.0
JUMP_STRETCH_NOISE = 4.0
#: A flip: the same step of a bone (a joint about its parent, shared by what hangs from it), back
#: within FLIP_MOST_FRAMES and FLIP_MOST_S (a longer wait at low rates pairs a spin's exit with a
#: later fast step); its least step grows as the frame time to this power (kicks at 24-30 fps step a
#: shin 10-16 cm in a frame).
FLIP_MOST_FRAMES = 24
FLIP_MOST_S = 0.4
FLIP_RATE_POWER = 1.5
#: A twist: what hangs below a knee or elbow turned about the thigh or upper arm off its path, moving
#: a joint at least TWIST_MIN_CM (the chord at the limb's radius) and JUMP_THRESHOLD robust deviations
#: above the limb's own steps, and turned back by the same angle (within JUMP_RETURN of it) within
#: FLIP_MOST_FRAMES at any rate: paired by angle, a real fast turn seldom comes back as exactly, so
#: this holds at 24 fps, where a kick's steps hide a flip's bone step (chosen on the training and
#: validation subjects: docs/RESULTS.md, "Flips at low rates").
TWIST_MIN_CM = 15.0
#: ... each a lone step: the turns either side of it at most this share of its own (a solver's spin
#: turns for frames on end, and a flip's pairing across two of them takes the real motion between).
TWIST_LONE = 0.5
#: A fault's entry and its exit at most this far apart (seconds) make one fault, every frame between
#: missing (a longer pairing at low rates joins two solver spins across the real motion between them) ...
FAULT_SPAN_S = 1 / 3
#: ... and for a swap, whose entry and exit nothing real looks like, this many frames.
SWAP_SPAN_FRAMES = 40
#: The frames either side of a fault too fast or spinning that go in as missing too (seconds): a
#: solver's spin turns slowly into and out of its fast steps, and those frames are as wrong ...
FAULT_MARGIN_S = 0.08
#: ... and of a fault that steps in and out (a flip, a swap, a jump), in frames.
FAULT_STEP_MARGIN_FRAMES = 1
#: The limbs a swap exchanges: the joints below the hip and the shoulder, left and right.
SWAP_LIMBS = (
    (("lShin", "lFoot", "lFoot_end"), ("rShin", "rFoot", "rFoot_end")),
    (("lForeArm", "lHand", "lHand_end"), ("rForeArm", "rHand", "rHand_end")),
)
FAULT_KINDS = ("fast", "spins", "swaps", "jumps")
#: How a summary names each kind of fault: (one, more)
FAULT_WORDS = {
    "fast": ("joint too fast", "joints too fast"),
    "spins": ("spinning bone", "spinning bones"),
    "swaps": ("left/right swap", "left/right swaps"),
    "jumps": ("jumping joint", "jumping joints"),
}


def fault_words(summary: dict, done: str = "repaired") -> str:
    """The faults a summary (or a dry run's analysis, ``done="found"``) counts, in words: "no faults
    found", "3 faults repaired on 40 frames: 2 spinning bones, 1 left/right swap"; "" where none
    were looked for (Repair Faults off)."""
    found = summary.get("faults_found") or {}
    if not found:
        return ""
    total = sum(found.values())
    if not total:
        return "no faults found"
    kinds = ", ".join(f"{n} {FAULT_WORDS.get(kind, (kind, kind))[n > 1]}" for kind, n in found.items() if n)
    frames = summary.get("fault_frames_repaired", 0)
    return f"{total} fault{'s' if total > 1 else ''} {done} on {frames} frame{'s' if frames != 1 else ''}: {kinds}"


def local_jitter_cm(joint_positions: npt.NDArray, fps: float, cm_per_unit: float = 1.0) -> npt.NDArray[np.float64]:
    """(frames - 1, joints) the jitter about each step between frames, cm (as :func:`jitter_cm`, over
    blocks of JITTER_BLOCK_S and the blocks either side, the largest): noise that changes over the
    take (the SNR protocol's per segment, a marker lost for a while) is met where it is. 0 where
    nothing is seen."""
    k = JITTER_DIFFERENCE_ORDER
    block = max(4 * k, int(round(JITTER_BLOCK_S * fps)))  # a fault of a few frames leaves most of a block
    steps = np.arange(max(len(joint_positions) - 1, 0)) + k // 2  # each step's row of the differences
    return _sigma_cm(_local_medians(_squared_differences(joint_positions), block, steps), cm_per_unit)


def _local_medians(values: npt.NDArray, block: int, rows: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """(len(rows), columns) for each of ``rows``, the largest of the medians (NaN left out) of each
    column of ``values`` (n, columns) over its block of ``block`` rows and the blocks either side; 0
    where nothing is seen."""
    n_blocks = max(1, -(-len(values) // block))
    padded = np.full((n_blocks * block, values.shape[1]), np.nan)
    padded[: len(values)] = values
    per_block = np.nan_to_num(_block_medians(padded.reshape(n_blocks, block, values.shape[1])))
    widest = per_block.copy()
    widest[1:] = np.maximum(widest[1:], per_block[:-1])
    widest[:-1] = np.maximum(widest[:-1], per_block[1:])
    return widest[np.minimum(rows // block, n_blocks - 1)]


def _block_medians(blocks: npt.NDArray) -> npt.NDArray[np.float64]:
    """(blocks, columns) the median of each (blocks, rows, columns) block's column over its values
    other than NaN, NaN where none: as ``np.nanmedian(blocks, axis=1)``, which is several times slower; only
    the columns with a NaN in a block loop."""
    seen = ~np.isnan(blocks)
    partly = ~seen.all(axis=1)
    some = np.nonzero(partly & seen.any(axis=1))
    if len(some[0]) > len(blocks):  # missing frames all over the take: nanmedian at once
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a block with nothing seen: NaN
            return np.nanmedian(blocks, axis=1)
    out = last_axis_medians(np.swapaxes(np.where(seen, blocks, 0.0), 1, 2))
    out[partly] = np.nan
    for b, j in zip(*some, strict=True):  # loops over the few blocks with a missing frame
        out[b, j] = np.median(blocks[b, seen[b, :, j], j])
    return out


def descendants(parents: npt.NDArray[np.int64] = MODEL_PARENTS) -> npt.NDArray[np.bool_]:
    """(joints, joints) True where the column joint is the row joint or below it."""
    below = np.eye(len(parents), dtype=bool)
    for j in range(len(parents)):  # parents come before their children
        if parents[j] >= 0:
            below[:, j] |= below[:, parents[j]]
    return below


def fault_spans(
    events: npt.NDArray[np.bool_],  # (frames - 1, joints) on the steps between frames
    margin_frames: int,
    span_frames: int,
) -> npt.NDArray[np.bool_]:
    """(frames, joints) the frames of each fault: each run of events (steps at most two apart)
    marks its frames; a run followed within ``span_frames`` by another (the fault's exit) marks
    every frame from the first to the second (the frames of the steps themselves included, the last
    sound one before and the first after); ``margin_frames`` more either side. A run from the take's
    first frame or to its last is none, and pairs with none: a reference pose (a T-pose) put before
    or after the motion, with nothing either side to fill it from."""
    n_frames = len(events) + 1
    out = np.zeros((n_frames, events.shape[1]), dtype=bool)
    for j in np.flatnonzero(events.any(axis=0)):  # loops over joints with events, then over their runs
        steps = np.flatnonzero(events[:, j])
        breaks = np.flatnonzero(np.diff(steps) > 2) + 1
        starts, ends = steps[np.r_[0, breaks]], steps[np.r_[breaks - 1, len(steps) - 1]] + 1  # ends: frames
        inside = (starts > 1) & (ends < n_frames - 2)  # not from the take's first pose or to its last
        starts, ends = starts[inside], ends[inside]
        k = 0
        while k < len(starts):
            paired = k + 1 < len(starts) and starts[k + 1] - ends[k] <= span_frames
            last = ends[k + 1] if paired else ends[k]
            out[max(0, starts[k] - margin_frames) : min(n_frames, last + 1 + margin_frames), j] = True
            k += 2 if paired else 1
    return out


def fast_joints(
    joint_positions: npt.NDArray, fps: float, cm_per_unit: float = 1.0, noise_floor_cm: npt.NDArray | float = 0.0
) -> npt.NDArray[np.bool_]:
    """(frames - 1, joints) True on the steps where a joint moves faster than FAULT_SPEED_MPS, far
    above its own steps and more than its ``noise_floor_cm`` (per step and joint, or per joint)."""
    step_cm = lengths(np.diff(joint_positions, axis=0)) * cm_per_unit
    with np.errstate(invalid="ignore"):
        fast = (step_cm * fps / 100.0 > FAULT_SPEED_MPS) & (step_cm > noise_floor_cm)
    return _standing_out(step_cm, fast)


def _standing_out(
    values: npt.NDArray, candidates: npt.NDArray[np.bool_], threshold: float = FAULT_THRESHOLD
) -> npt.NDArray[np.bool_]:
    """(rows, columns) True where a ``candidates`` value is ``threshold`` robust deviations above its
    column's median (the medians, most of the time, worked out only for columns with a candidate)."""
    out = np.zeros(values.shape, dtype=bool)
    columns = np.flatnonzero(candidates.any(axis=0))
    if len(columns):
        seen = values[:, columns]
        median = np.nan_to_num(column_medians(seen))
        spread = np.maximum(1.4826 * np.nan_to_num(column_medians(np.abs(seen - median))), 1e-9)
        with np.errstate(invalid="ignore"):
            out[:, columns] = candidates[:, columns] & ((seen - median) / spread > threshold)
    return out


def spinning_bones(
    joint_positions: npt.NDArray,
    fps: float,
    cm_per_unit: float = 1.0,
    noise_floor_cm: npt.NDArray | float = 0.0,
    parents: npt.NDArray[np.int64] = MODEL_PARENTS,
) -> npt.NDArray[np.bool_]:
    """(frames - 1, joints) True on the steps where the bone to a joint from its parent turns faster
    than the spin limit while its length holds (within BONE_LENGTH_TOLERANCE), far above its own
    turns, and the turn moves the joint more than its ``noise_floor_cm`` and SPIN_MIN_CM."""
    limit = np.radians(min(SPIN_LIMIT_DEG_S / fps, SPIN_LIMIT_MAX_DEG))
    child = np.flatnonzero(np.asarray(parents) >= 0)
    bones = joint_positions[:, child] - joint_positions[:, np.asarray(parents)[child]]
    size = lengths(bones)
    before, after = bones[:-1], bones[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        cosine = np.einsum("fjk,fjk->fj", before, after) / (size[:-1] * size[1:])
        held = np.abs(size[1:] - size[:-1]) <= BONE_LENGTH_TOLERANCE * np.maximum(size[1:], size[:-1])
        angle = np.arccos(np.clip(cosine, -1.0, 1.0))
        moved_cm = lengths(after - before) * cm_per_unit
        floor = np.maximum(SPIN_MIN_CM, np.broadcast_to(noise_floor_cm, moved_cm.shape[:1] + (len(parents),))[:, child])
        turning = _standing_out(angle, (angle > limit) & held & (moved_cm > floor))
    out = np.zeros((len(joint_positions) - 1, joint_positions.shape[1]), dtype=bool)
    out[:, child] = turning
    return out


def swapped_limbs(
    joint_positions: npt.NDArray, cm_per_unit: float = 1.0, noise_floor_cm: npt.NDArray | float = 0.0
) -> npt.NDArray[np.bool_]:
    """(frames - 1, joints) True on the steps where a left limb and its right one trade places (each
    nearer where the other was than SWAP_RATIO of how far they moved, which is more than
    SWAP_MIN_CM and the limbs' joints' ``noise_floor_cm`` together), on both limbs' joints."""
    floors = np.broadcast_to(noise_floor_cm, (len(joint_positions) - 1, joint_positions.shape[1]))
    out = np.zeros((len(joint_positions) - 1, joint_positions.shape[1]), dtype=bool)
    for left_names, right_names in SWAP_LIMBS:
        left, right = [np.array([MODEL_JOINTS.index(n) for n in side]) for side in (left_names, right_names)]
        now_l, now_r = joint_positions[:-1, left], joint_positions[:-1, right]
        next_l, next_r = joint_positions[1:, left], joint_positions[1:, right]
        same = lengths(next_l - now_l) + lengths(next_r - now_r)  # (steps, pairs), NaN where a joint is not seen
        cross = lengths(next_l - now_r) + lengths(next_r - now_l)
        seen = np.isfinite(same) & np.isfinite(cross)  # the pairs seen in both frames (an unmapped toe: the rest)
        same, cross = np.where(seen, same, 0.0).sum(axis=1), np.where(seen, cross, 0.0).sum(axis=1)
        with np.errstate(invalid="ignore"):
            least = np.maximum(SWAP_MIN_CM, floors[:, np.r_[left, right]].sum(axis=1))
            swap = (cross < SWAP_RATIO * same) & (same * cm_per_unit >= least)
        out[:, np.r_[left, right]] |= swap[:, None]
    return out


def jumping_joints(
    joint_positions: npt.NDArray,
    fps: float,
    cm_per_unit: float = 1.0,
    noise_floor_cm: npt.NDArray | float = 0.0,
    parents: npt.NDArray[np.int64] = MODEL_PARENTS,
) -> npt.NDArray[np.bool_]:
    """(frames, joints) True on the frames where one joint has left its path for a few frames: a
    step off it (see JUMP_*), its parent and children not stepping with it, and a step back."""
    parents = np.asarray(parents)
    neighbours = [np.r_[parents[j], np.flatnonzero(parents == j)] for j in range(len(parents))]
    stretch = bone_stretch_steps(joint_positions, parents) * cm_per_unit
    least_stretch = np.full(stretch.shape, np.inf)
    columns = np.flatnonzero((stretch >= JUMP_STRETCH_CM).any(axis=0))  # a rig's bones never stretch: often none
    if len(columns):
        block = max(4, int(round(JITTER_BLOCK_S * fps)))
        seen = np.where(stretch[:, columns] > 0, stretch[:, columns], np.nan)
        least_stretch[:, columns] = np.maximum(
            JUMP_STRETCH_CM, JUMP_STRETCH_NOISE * _local_medians(seen, block, np.arange(len(stretch)))
        )
    return _stepped_off(
        joint_positions, fps, cm_per_unit, noise_floor_cm, JUMP_MOST_FRAMES, neighbours, 1.0, (stretch, least_stretch)
    )


def bone_stretch_steps(joint_positions: npt.NDArray, parents: npt.NDArray[np.int64] = MODEL_PARENTS) -> npt.NDArray:
    """(frames - 1, joints) how much the bones at each joint (to its parent and its children) change
    their length from one frame to the next, the most of them (0 where not seen): a joint that leaves
    its bones' ends behind stretches them, a body's motion does not."""
    parents = np.asarray(parents)
    child = np.flatnonzero(parents >= 0)
    size = np.full(joint_positions.shape[:2], np.nan)
    size[:, child] = lengths(joint_positions[:, child] - joint_positions[:, parents[child]])
    change = np.nan_to_num(np.abs(np.diff(size, axis=0)))  # (steps, joints): the bone to each joint's parent
    out = change.copy()
    for j in child:  # the bone to a child counts at its parent too
        np.maximum(out[:, parents[j]], change[:, j], out=out[:, parents[j]])
    return out


def flipped_bones(
    joint_positions: npt.NDArray,
    fps: float,
    cm_per_unit: float = 1.0,
    noise_floor_cm: npt.NDArray | float = 0.0,
    parents: npt.NDArray[np.int64] = MODEL_PARENTS,
) -> npt.NDArray[np.bool_]:
    """(frames, joints) True on the frames where the bone to a joint from its parent has turned off
    its path for a while: a step of the joint about its parent (see JUMP_*), and a step back within
    FLIP_MOST_FRAMES and FLIP_MOST_S (a solver's wrong twist turns the limb below and turns it back)."""
    parents = np.asarray(parents)
    bones = np.zeros_like(np.asarray(joint_positions, dtype=np.float64))
    child = parents >= 0
    bones[:, child] = joint_positions[:, child] - joint_positions[:, parents[child]]
    most = min(FLIP_MOST_FRAMES, int(round(FLIP_MOST_S * fps)))
    return _stepped_off(bones, fps, cm_per_unit, noise_floor_cm, most, None, FLIP_RATE_POWER)


def twisted_limbs(
    joint_positions: npt.NDArray, cm_per_unit: float = 1.0, noise_floor_cm: npt.NDArray | float = 0.0
) -> npt.NDArray[np.bool_]:
    """(frames, joints) True on the frames where the joints below a knee or elbow (LIMBS) have
    turned about the thigh or upper arm off their path and back (see TWIST_*), the turn moving them
    more than their ``noise_floor_cm``."""
    n_frames, n_joints = joint_positions.shape[:2]
    out = np.zeros((n_frames, n_joints), dtype=bool)
    if n_frames < 6:
        return out
    floors = np.broadcast_to(noise_floor_cm, (n_frames - 1, n_joints))
    for top_name, axis_name, below_names in LIMBS:
        top, bottom = MODEL_JOINTS.index(top_name), MODEL_JOINTS.index(axis_name)
        below = np.array([MODEL_JOINTS.index(n) for n in below_names])
        turn, radius = _twists(joint_positions[:, top], joint_positions[:, bottom], joint_positions[:, below])
        entry = np.zeros_like(turn)
        entry[1:-1] = _wrapped(turn[1:-1] - (turn[:-2] + turn[2:]) / 2)  # a step off the path: its angle
        # the least radius about the entry, which the turns beside it share (a leg kicking straight has none)
        radius = np.minimum(radius, np.minimum(np.r_[radius[1:], np.inf], np.r_[np.inf, radius[:-1]])) * cm_per_unit
        size = 2 * radius * np.abs(np.sin(entry / 2))  # how far the turn moves the joints (cm)
        with np.errstate(invalid="ignore"):
            large = size >= np.maximum(TWIST_MIN_CM, floors[:, below].max(axis=1))
        candidate = _standing_out(size[:, None], large[:, None], JUMP_THRESHOLD)[:, 0]
        with np.errstate(invalid="ignore"):  # the step itself, not the echoes either side of it, and a lone one
            candidate[1:-1] &= (size[1:-1] >= size[:-2]) & (size[1:-1] >= size[2:])
            candidate[1:-1] &= np.maximum(np.abs(turn[:-2]), np.abs(turn[2:])) <= TWIST_LONE * np.abs(turn[1:-1])
        for a, b in _pairs(
            np.flatnonzero(candidate),
            FLIP_MOST_FRAMES,
            lambda a, b, e=entry: abs(_wrapped(e[a] + e[b])) <= JUMP_RETURN * max(abs(e[a]), abs(e[b])),
        ):
            out[a + 1 : b + 1, below] = True
    return out


def _wrapped(angle):
    """``angle`` (radians, or an array of them) in [-pi, pi): a turn of nearly half a circle reads
    either way, so one back by the same angle may read as another the same way."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _twists(
    top: npt.NDArray, bottom: npt.NDArray, below: npt.NDArray
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(steps,) the signed turn (radians) of the joints ``below`` (frames, k, 3) about the axis from
    ``top`` to ``bottom`` (frames, 3) between frames, the axis's own swing taken out (each frame's
    offsets carried to the next axis by the least rotation), and (steps,) the largest radius about the
    axis the joints keep over the step (NaN where none is seen)."""
    axis = bottom - top
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = axis / lengths(axis)[:, None]
    offsets = below - bottom[:, None]
    radial = offsets - np.einsum("fkc,fc->fk", offsets, axis)[..., None] * axis[:, None]  # off the axis
    a, b = axis[:-1], axis[1:]
    swing, cosine = np.cross(a, b), np.einsum("fc,fc->f", a, b)
    before = radial[:-1]  # carried by the rotation that takes a to b (Rodrigues, unnormalised axis)
    after = radial[1:]
    with np.errstate(invalid="ignore", divide="ignore"):  # an axis turned right round in a step: no turn read
        carried = (
            before * cosine[:, None, None]
            + np.cross(swing[:, None], before)
            + swing[:, None] * (np.einsum("fc,fkc->fk", swing, before) / (1 + cosine)[:, None])[..., None]
        )
        sine = np.einsum("fkc,fc->f", np.nan_to_num(np.cross(carried, after), posinf=0.0, neginf=0.0), b)
        carried = np.nan_to_num(carried, posinf=0.0, neginf=0.0)
        turn = np.arctan2(sine, np.einsum("fkc,fkc->f", carried, np.nan_to_num(after)))
    r = lengths(radial)
    kept = np.minimum(r[:-1], r[1:])  # NaN where either end is unseen
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a step with no joint seen: NaN
        return turn, np.nanmax(kept, axis=1)


def _pairs(steps: npt.NDArray[np.int64], most_frames: int, undoes):
    """(entry, exit) pairs among the sorted ``steps``: each entry with the first later step, 2 to
    ``most_frames`` after it, that ``undoes(entry, exit)``; the next entry after that exit."""
    k = 0
    while k < len(steps):
        a = steps[k]
        later = steps[(steps >= a + 2) & (steps <= a + most_frames)]
        back = [b for b in later if undoes(a, b)]
        if back:
            yield a, back[0]
            k = int(np.searchsorted(steps, back[0], side="right"))
        else:
            k += 1


def _stepped_off(
    values, fps, cm_per_unit, noise_floor_cm, most_frames, neighbours, power, stretch=None
) -> npt.NDArray[np.bool_]:
    """(frames, joints) the frames between a step of a joint's ``values`` (frames, joints, 3) off
    their path (larger than the joint's ``noise_floor_cm``) and the step back that undoes it within
    ``most_frames``; with ``neighbours`` (per joint, the joints whose steps must be smaller) only
    steps that those do not share; with ``stretch`` ((steps, joints) how much each step stretches the
    joint's bones, and the least that counts, cm) a step that stretches them needs only JUMP_MIN_CM,
    not the noise floor: its own guard is the bones' local change, which the jitter raises and
    motion does not (the noise floor, from the joint's steps, rises with fast motion at low rates)."""
    n_frames, n_joints = values.shape[:2]
    out = np.zeros((n_frames, n_joints), dtype=bool)
    if n_frames < 6:
        return out
    velocity = np.diff(np.asarray(values, dtype=np.float64), axis=0)
    step = np.zeros_like(velocity)
    step[1:-1] = velocity[1:-1] - (velocity[:-2] + velocity[2:]) / 2  # an entry: its size; elsewhere small
    size = lengths(step)
    with np.errstate(invalid="ignore"):
        least = np.maximum(JUMP_MIN_CM * max(1.0, JUMP_FULL_FPS / fps) ** power, noise_floor_cm)
        large = size * cm_per_unit >= least
    candidate = _standing_out(size, large, JUMP_THRESHOLD)
    if stretch is not None:  # a step that stretches its bones as no motion does: the full-rate least
        stretched, least_stretch = stretch
        with np.errstate(invalid="ignore"):
            stretching = (size * cm_per_unit >= JUMP_MIN_CM) & (stretched >= least_stretch)
        candidate |= _standing_out(stretched, stretching, JUMP_THRESHOLD)
    with np.errstate(invalid="ignore"):  # the step itself, not the half-size echoes either side of it
        candidate[1:-1] &= (size[1:-1] >= size[:-2]) & (size[1:-1] >= size[2:])
    for j in np.flatnonzero(candidate[:, 1:].any(axis=0)) + 1:  # loops over joints with candidates, then over them
        steps = np.flatnonzero(candidate[:, j])
        if neighbours is not None:  # only the steps its neighbours do not share
            taken = np.nan_to_num(size[np.ix_(steps, neighbours[j])])  # a neighbour not seen takes none of it
            steps = steps[np.all(taken <= JUMP_SHARED * size[steps, j][:, None], axis=1)]
        for a, b in _pairs(
            steps,
            most_frames,
            lambda a, b, j=j: lengths(step[a, j] + step[b, j]) <= JUMP_RETURN * max(size[a, j], size[b, j]),
        ):
            out[a + 1 : b + 1, j] = True
    return out


def find_faults(
    joint_positions: npt.NDArray,  # (frames, 22, 3), NaN where missing
    fps: float,
    cm_per_unit: float = 1.0,
) -> dict[str, npt.NDArray[np.bool_]]:
    """Kind (FAULT_KINDS) -> (frames, 22) the frames and joints of each kind of fault: joints too
    fast, bones spinning (the joint and those below it), left and right limbs swapped, one joint
    jumped off for a few frames."""
    margin, span = int(round(FAULT_MARGIN_S * fps)), int(round(FAULT_SPAN_S * fps))
    joint_positions = joint_major(joint_positions)
    floor = FAULT_NOISE_MULTIPLE * local_jitter_cm(joint_positions, fps, cm_per_unit)  # (steps, joints) cm
    below = descendants().astype(np.float32)  # a float product: BLAS (integer products are not), exact for 0 and 1
    spins = (spinning_bones(joint_positions, fps, cm_per_unit, floor).astype(np.float32) @ below) > 0
    flips = (flipped_bones(joint_positions, fps, cm_per_unit, floor).astype(np.float32) @ below) > 0  # and below it
    flips |= twisted_limbs(joint_positions, cm_per_unit, floor)
    return {
        "fast": fault_spans(fast_joints(joint_positions, fps, cm_per_unit, floor), margin, span),
        "spins": fault_spans(spins, margin, span) | widened(flips, FAULT_STEP_MARGIN_FRAMES),
        "swaps": fault_spans(swapped_limbs(joint_positions, cm_per_unit, floor), 0, SWAP_SPAN_FRAMES),  # +1 frame
        "jumps": widened(jumping_joints(joint_positions, fps, cm_per_unit, floor), FAULT_STEP_MARGIN_FRAMES),
    }


def joint_major(values: npt.NDArray) -> npt.NDArray[np.float64]:
    """(frames, joints, ...) float64 with each joint's frames side by side in memory (a copy unless
    they already are): the finders work per joint and take medians over frames, a third faster so."""
    return np.swapaxes(np.ascontiguousarray(np.swapaxes(values, 0, 1), dtype=np.float64), 0, 1)


def widened(mask: npt.NDArray[np.bool_], frames: int) -> npt.NDArray[np.bool_]:
    """(frames, joints) ``mask`` with ``frames`` more either side of each run."""
    if frames <= 0:
        return mask
    padded = np.pad(mask.astype(np.int64), ((frames + 1, frames), (0, 0)))
    total = np.cumsum(padded, axis=0)
    return (total[2 * frames + 1 :] - total[: -2 * frames - 1]) > 0
