"""The paper's corruption protocol, and realistic corruptions beyond it (pure numpy, seeded).

Every function takes a ``numpy.random.Generator``: the same seed gives the same corruption.

* Jitter at an SNR in dB (paper section 3.3): the signal power of each root-relative coordinate
  channel (joint x/y/z minus the root's) is its mean square over each 120-frame segment; the
  Gaussian noise of that channel and segment has power ``P / 10**(snr_db / 10)``. The root's own
  channels have zero root-relative power and get no noise.
* Missing joints (paper section 4.3): a joint's 3 coordinates missing for a contiguous gap of
  ``gap_frames`` inside every 120-frame segment.
* Beyond the paper: jitter of a fixed sigma in cm, single-frame spikes (pops), random
  occlusion gaps on random joints.
* Faults, what a solver gets physically wrong, each at seeded random places that do not overlap:
  limb flips (the joints below the knee or elbow turned 90-180 degrees about the thigh or upper arm
  for 5-20 frames: a solver's wrong twist, bone lengths kept), left/right leg or arm swaps (the
  joints below the hips or shoulders traded for 3-30 frames) and one-joint jumps (10-30 cm off for
  3-10 frames). Each returns the faulty (frame, joint) entries: those it moved FAULT_VISIBLE_CM or more.
"""

from __future__ import annotations

import logging

import numpy as np
import numpy.typing as npt

from .jointset import LIMBS, MODEL_JOINTS, ROOT_JOINT
from .rotations import axis_angle_to_matrix

SEGMENT_FRAMES = 120
#: A fault counts on the frames and joints it moves at least this far (cm): a flip of a straight
#: limb, or a swap of legs side by side, moves little and is no fault a viewer sees.
FAULT_VISIBLE_CM = 5.0
#: Faults are this many frames apart at least, and this many per 1000 frames (at least one a take).
FAULT_SPACING_FRAMES = 10
FAULTS_PER_1000_FRAMES = 4.0
#: (upper bone's start, its end, the joints below it) for each limb a flip turns
FLIP_LIMBS = tuple(tuple(MODEL_JOINTS.index(n) for n in (top, middle, *below)) for top, middle, below in LIMBS)
#: the joints a swap trades: below the hips, and below the shoulders
SWAP_PAIRS = tuple(
    (tuple(MODEL_JOINTS.index("l" + n) for n in names), tuple(MODEL_JOINTS.index("r" + n) for n in names))
    for names in (("Shin", "Foot", "Foot_end"), ("ForeArm", "Hand", "Hand_end"))
)
log = logging.getLogger(__name__)


def _segment_ids(n_frames: int, segment_frames: int) -> npt.NDArray[np.int64]:
    return np.arange(n_frames) // segment_frames


def snr_sigma_cm(
    joint_positions: npt.NDArray, snr_db: float, segment_frames: int = SEGMENT_FRAMES, root_joint: int = ROOT_JOINT
) -> npt.NDArray[np.float64]:
    """Noise sigma (cm) per frame and coordinate, (frames, joints, 3), for jitter at ``snr_db``."""
    relative = joint_positions - joint_positions[:, root_joint : root_joint + 1]
    seg = _segment_ids(len(joint_positions), segment_frames)
    flat = (relative**2).reshape(len(relative), -1)
    finite = np.isfinite(flat)
    power = np.zeros((seg[-1] + 1, flat.shape[1]))
    counts = np.zeros_like(power)
    np.add.at(power, seg, np.where(finite, flat, 0.0))
    np.add.at(counts, seg, finite)
    power /= np.maximum(counts, 1)  # missing coordinates do not count towards the signal
    sigma = np.sqrt(power / 10.0 ** (snr_db / 10.0))
    return sigma[seg].reshape(joint_positions.shape)


def add_jitter_snr(
    joint_positions: npt.NDArray,
    snr_db: float,
    rng: np.random.Generator,
    segment_frames: int = SEGMENT_FRAMES,
    root_joint: int = ROOT_JOINT,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Gaussian jitter at ``snr_db``: (noisy positions, sigma per frame and coordinate in cm)."""
    sigma = snr_sigma_cm(joint_positions, snr_db, segment_frames, root_joint)
    moving = np.arange(joint_positions.shape[1]) != root_joint
    log.info(
        "jitter at %.1f dB SNR: sigma %.2f cm on average (%.2f-%.2f cm over segments and channels)",
        snr_db,
        sigma[:, moving].mean(),
        sigma[:, moving].min(),
        sigma[:, moving].max(),
    )
    return joint_positions + rng.standard_normal(joint_positions.shape) * sigma, sigma


def add_jitter_cm(joint_positions: npt.NDArray, sigma_cm: float, rng: np.random.Generator) -> npt.NDArray[np.float64]:
    """Gaussian jitter of a fixed ``sigma_cm`` on every coordinate, the root included."""
    return joint_positions + rng.standard_normal(joint_positions.shape) * sigma_cm


def gap_mask(
    n_frames: int,
    n_joints: int,
    joint: int,
    gap_frames: int,
    rng: np.random.Generator,
    segment_frames: int = SEGMENT_FRAMES,
) -> npt.NDArray[np.bool_]:
    """(frames, joints) missing mask: ``joint`` missing for ``gap_frames`` contiguous frames at a
    random place inside every segment (a last segment shorter than the gap is missing whole)."""
    if not 0 < gap_frames <= segment_frames:
        raise ValueError(f"gap_frames must be in 1..{segment_frames}")
    mask = np.zeros((n_frames, n_joints), dtype=bool)
    seg_starts = np.arange(0, n_frames, segment_frames)
    seg_lengths = np.minimum(seg_starts + segment_frames, n_frames) - seg_starts
    offsets = rng.integers(0, np.maximum(seg_lengths - gap_frames, 0) + 1)  # a gap fits inside its segment
    frames = (seg_starts + offsets)[:, None] + np.arange(gap_frames)[None, :]
    seg_end = (seg_starts + seg_lengths)[:, None]
    frames = np.where(frames < seg_end, frames, -1)
    mask[frames[frames >= 0], joint] = True
    return mask


def random_occlusion_mask(
    n_frames: int,
    n_joints: int,
    rng: np.random.Generator,
    gaps_per_joint_per_1000_frames: float = 2.0,
    min_frames: int = 5,
    max_frames: int = 60,
    joints: npt.NDArray[np.int64] | None = None,
) -> npt.NDArray[np.bool_]:
    """(frames, joints) missing mask of random occlusion gaps on random joints (never the root by default)."""
    candidates = np.arange(1, n_joints) if joints is None else np.asarray(joints)
    n_gaps = rng.poisson(gaps_per_joint_per_1000_frames * len(candidates) * n_frames / 1000.0)
    mask = np.zeros((n_frames, n_joints), dtype=bool)
    if n_gaps == 0:
        return mask
    which = rng.choice(candidates, size=n_gaps)
    lengths = rng.integers(min_frames, max_frames + 1, size=n_gaps)
    starts = rng.integers(0, max(1, n_frames - min_frames), size=n_gaps)
    offsets = np.arange(max_frames)[None, :]
    frames = starts[:, None] + offsets
    keep = (offsets < lengths[:, None]) & (frames < n_frames)
    mask[frames[keep], np.broadcast_to(which[:, None], frames.shape)[keep]] = True
    return mask


def add_spikes(
    joint_positions: npt.NDArray,
    rng: np.random.Generator,
    rate: float = 0.002,
    magnitude_cm: float = 15.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Single-frame pops: each (frame, joint) is hit with probability ``rate`` by an offset of
    random direction and a length between half and all of ``magnitude_cm``. Returns (positions, spike mask)."""
    n_frames, n_joints = joint_positions.shape[:2]
    spikes = rng.random((n_frames, n_joints)) < rate
    direction = rng.standard_normal((n_frames, n_joints, 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    length = magnitude_cm * rng.uniform(0.5, 1.0, size=(n_frames, n_joints, 1))
    return joint_positions + np.where(spikes[..., None], direction * length, 0.0), spikes


def apply_missing(
    joint_positions: npt.NDArray, missing_mask: npt.NDArray[np.bool_], fill: float = np.nan
) -> npt.NDArray[np.float64]:
    """Positions with the masked joints' coordinates replaced by ``fill`` (NaN; the paper's M ⊙ X uses 0)."""
    return np.where(missing_mask[..., None], fill, joint_positions)


def fault_places(
    n_frames: int, rng: np.random.Generator, min_frames: int, max_frames: int, per_1000_frames: float
) -> list[tuple[int, int]]:
    """(start, frames) of non-overlapping faults, FAULT_SPACING_FRAMES apart and clear of the take's
    ends, as many as ``per_1000_frames`` asks (at least one where one fits)."""
    wanted = max(1, int(round(per_1000_frames * n_frames / 1000.0)))
    places: list[tuple[int, int]] = []
    for _ in range(50 * wanted):  # draws until enough fit
        if len(places) == wanted:
            break
        length = int(rng.integers(min_frames, max_frames + 1))
        if n_frames - length - 2 * FAULT_SPACING_FRAMES <= 0:
            break
        start = int(rng.integers(FAULT_SPACING_FRAMES, n_frames - length - FAULT_SPACING_FRAMES + 1))
        if all(start + length + FAULT_SPACING_FRAMES <= s or s + n + FAULT_SPACING_FRAMES <= start for s, n in places):
            places.append((start, length))
    return sorted(places)


def _moved(before: npt.NDArray, after: npt.NDArray) -> npt.NDArray[np.bool_]:
    return np.linalg.norm(after - before, axis=-1) >= FAULT_VISIBLE_CM


def add_limb_flips(
    joint_positions: npt.NDArray,
    rng: np.random.Generator,
    min_frames: int = 5,
    max_frames: int = 20,
    min_deg: float = 90.0,
    max_deg: float = 180.0,
    per_1000_frames: float = FAULTS_PER_1000_FRAMES,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Limb flips: for each fault a random limb's joints below its knee or elbow turned by a random
    angle (either way) about the thigh or upper arm. Returns (positions, faulty (frames, joints))."""
    out = np.array(joint_positions, dtype=np.float64, copy=True)
    for start, length in fault_places(len(out), rng, min_frames, max_frames, per_1000_frames):
        top, middle, *below = FLIP_LIMBS[int(rng.integers(len(FLIP_LIMBS)))]
        angle = np.radians(rng.uniform(min_deg, max_deg)) * rng.choice([-1.0, 1.0])
        span = slice(start, start + length)
        axis = out[span, middle] - out[span, top]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        turn = axis_angle_to_matrix(axis, np.full(length, angle))  # (frames, 3, 3)
        pivot = out[span, middle][:, None]
        out[span, below] = np.einsum("fij,fkj->fki", turn, out[span, below] - pivot) + pivot
    return out, _moved(joint_positions, out)


def add_limb_swaps(
    joint_positions: npt.NDArray,
    rng: np.random.Generator,
    min_frames: int = 3,
    max_frames: int = 30,
    per_1000_frames: float = FAULTS_PER_1000_FRAMES,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Left/right swaps: for each fault the legs' (or the arms') joints below the hips (shoulders)
    traded between the sides. Returns (positions, faulty (frames, joints))."""
    out = np.array(joint_positions, dtype=np.float64, copy=True)
    for start, length in fault_places(len(out), rng, min_frames, max_frames, per_1000_frames):
        left, right = SWAP_PAIRS[int(rng.integers(len(SWAP_PAIRS)))]
        span = slice(start, start + length)
        out[span, list(left)], out[span, list(right)] = out[span, list(right)], out[span, list(left)].copy()
    return out, _moved(joint_positions, out)


def add_joint_jumps(
    joint_positions: npt.NDArray,
    rng: np.random.Generator,
    min_frames: int = 3,
    max_frames: int = 10,
    min_cm: float = 10.0,
    max_cm: float = 30.0,
    per_1000_frames: float = FAULTS_PER_1000_FRAMES,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """One-joint jumps: for each fault a random joint (never the root) moved by one offset of random
    direction and length for its frames. Returns (positions, faulty (frames, joints))."""
    out = np.array(joint_positions, dtype=np.float64, copy=True)
    for start, length in fault_places(len(out), rng, min_frames, max_frames, per_1000_frames):
        joint = int(rng.integers(1, out.shape[1]))
        direction = rng.standard_normal(3)
        out[start : start + length, joint] += direction / np.linalg.norm(direction) * rng.uniform(min_cm, max_cm)
    return out, _moved(joint_positions, out)
