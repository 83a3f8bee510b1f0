"""Training data: CMU takes split by subject, windows, augmentation and on-the-fly corruption.

Preprocessing is the add-on's own (``eld_blender.core.pipeline.window_inputs``): the model is
trained on exactly what it will be given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from eld_blender.core.cmu import read_index, take_model_positions
from eld_blender.core.corruption import (
    add_jitter_cm,
    add_jitter_snr,
    add_spikes,
    gap_mask,
    random_occlusion_mask,
)
from eld_blender.core.jointset import LEFT_KNEE, MODEL_JOINTS, MODEL_PARENTS, ROOT_JOINT
from eld_blender.core.normalize import ModelSpace, bone_lengths
from eld_blender.core.pipeline import PipelineSettings, window_inputs
from eld_blender.core.rates import sample_at
from eld_blender.core.windowing import window_starts

#: Split by CMU subject. Every subject is retargeted onto one body, so the split is by the person
#: and style of motion. Boxing (02_05) exists only for subject 02 and dancing only for subject 05,
#: so both are held out for the test; the martial-arts subject (135) gives training fast strikes.
SPLIT: dict[str, tuple[str, ...]] = {
    "train": ("03", "06", "07", "10", "14", "135"),
    "val": ("09", "12"),
    "test": ("02", "05"),
}

MIRROR = np.array(
    [
        MODEL_JOINTS.index("l" + n[1:]) if n[0] == "r" else MODEL_JOINTS.index("r" + n[1:]) if n[0] == "l" else i
        for i, n in enumerate(MODEL_JOINTS)
    ]
)


@dataclass
class TrainingTake:
    name: str
    subject: str
    motion_type: str
    positions: npt.NDArray[np.float64]  # (frames, 22, 3) cm, Y up


def load_split(data_dir: str, subjects: tuple[str, ...], limit: int | None = None) -> list[TrainingTake]:
    takes = []
    for entry in read_index(data_dir):
        if entry.subject in subjects:
            positions, _ = take_model_positions(entry.path)
            takes.append(TrainingTake(entry.path.rsplit("/", 1)[-1], entry.subject, entry.motion_type, positions))
            if limit and len(takes) >= limit:
                break
    return takes


def reference_bone_lengths(takes: list[TrainingTake]) -> npt.NDArray[np.float64]:
    return bone_lengths(takes[0].positions[:1])[0]


@dataclass(frozen=True)
class Augment:
    mirror: bool = False  # swap left and right (and x), half the time
    bone_scale: float = 0.0  # per-bone length factor in [1 - s, 1 + s], the same on both sides
    speed: float = 0.0  # play faster or slower by a factor in [1 - s, 1 + s]
    # A share of the windows play faster still, by a factor log-uniform in [1, fast] (0: off): the
    # training subjects walk, while running and jumping move three to four times as fast.
    fast: float = 0.0
    fast_share: float = 0.5
    # Capture rates, log-uniform in [low, high] fps (): each window is the take sampled at that
    # rate, as a capture at it would be, and the noise is added after, per captured frame.
    rates: tuple[float, ...] = ()


def _rescale_bones(positions: npt.NDArray, factors: npt.NDArray) -> npt.NDArray:
    out = positions.copy()
    for j in range(1, positions.shape[1]):
        p = MODEL_PARENTS[j]
        out[:, j] = out[:, p] + (positions[:, j] - positions[:, p]) * factors[j]
    return out


def sample_window(
    take: TrainingTake, start: int, window: int, aug: Augment, rng: np.random.Generator, source_fps: float = 120.0
) -> tuple[npt.NDArray, float]:
    """A clean window (window, 22, 3) from about ``start``, augmented, and the rate it is captured at.

    The person moves ``speed`` times as fast as in the take, and the window samples that motion at
    the capture rate: ``source_fps * speed / fps`` source frames a frame. A take too short for the
    window at that rate is sampled faster (its rate goes up until the window fits)."""
    speed = 1.0 + rng.uniform(-aug.speed, aug.speed) if aug.speed else 1.0
    if aug.fast and rng.random() < aug.fast_share:
        speed = float(np.exp(rng.uniform(0.0, np.log(aug.fast))))
    fps = float(np.exp(rng.uniform(np.log(aug.rates[0]), np.log(aug.rates[1])))) if aug.rates else source_fps
    last = len(take.positions) - 1
    step = min(source_fps * speed / fps, last / (window - 1))
    first = min(float(start), last - (window - 1) * step)
    if step == 1.0 and first == int(first):
        crop = take.positions[int(first) : int(first) + window]
    else:
        crop = sample_at(take.positions, first + np.arange(window) * step)
    if aug.mirror and rng.random() < 0.5:
        crop = crop[:, MIRROR] * np.array([-1.0, 1.0, 1.0])
    if aug.bone_scale:
        factors = 1.0 + rng.uniform(-aug.bone_scale, aug.bone_scale, size=len(MODEL_JOINTS))
        factors = np.where(MIRROR < np.arange(len(MIRROR)), factors[MIRROR], factors)  # symmetric
        crop = _rescale_bones(crop, factors)
    return crop, source_fps * speed / step


def training_corruption(clean: npt.NDArray, rng: np.random.Generator) -> tuple[npt.NDArray, npt.NDArray[np.bool_]]:
    """A training corruption: jitter (SNR 1-30 dB or 0-4 cm), gaps, occlusions, spikes. NaN marks missing."""
    n_frames, n_joints = clean.shape[:2]
    noisy = clean
    kind = rng.random()
    if kind < 0.5:
        noisy, _ = add_jitter_snr(noisy, rng.uniform(1.0, 30.0), rng)
    elif kind < 0.9:
        noisy = add_jitter_cm(noisy, rng.uniform(0.0, 4.0), rng)
    missing = np.zeros((n_frames, n_joints), dtype=bool)
    if rng.random() < 0.5:
        joint = LEFT_KNEE if rng.random() < 0.5 else int(rng.integers(1, n_joints))
        # a third of the gaps cover the whole window (the paper's 120-frame gaps in 120-frame segments)
        length = n_frames if rng.random() < 0.3 else int(rng.integers(10, n_frames + 1))
        missing |= gap_mask(n_frames, n_joints, joint, min(length, 120), rng)
    if rng.random() < 0.3:
        missing |= random_occlusion_mask(n_frames, n_joints, rng, 3.0, 5, 60)
    if rng.random() < 0.2:
        noisy, _ = add_spikes(noisy, rng, rate=0.005, magnitude_cm=rng.uniform(5.0, 30.0))
    return np.where(missing[..., None], np.nan, noisy), missing


def make_example(
    clean: npt.NDArray,
    noisy: npt.NDArray,
    missing: npt.NDArray[np.bool_],
    settings: PipelineSettings,
    reference_lengths: npt.NDArray,
    fps: float | None = None,  # the window's capture rate (None: the model's own)
    first: int = 0,  # the window starts at this frame of the clips (which may be longer than a window)
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """(input (window, channels), target (window, 3J)) for the window at ``first``, through the add-on's
    preprocessing of the whole clip (its gaps filled from all of it). The target is the clean pose
    relative to the clean root, in the same turned, normalised frame."""
    scale = float(np.sum(bone_lengths(clean[:1])[0]) / np.sum(reference_lengths))
    inputs, frames = window_inputs(noisy, missing, settings, body_scale=scale, fps=fps)
    pick = int(np.flatnonzero(window_starts(len(clean), settings.window, settings.hop) == first)[0])
    clean = clean[first : first + settings.window]
    space = ModelSpace(body_scale=scale, coordinate_scale_cm=settings.coordinate_scale_cm)
    target, clean_root = space.to_model(clean)
    target = target.reshape(len(clean), -1, 3).astype(np.float64)
    if settings.root_track:  # the clean root's path about the noisy window's mean root
        target[:, ROOT_JOINT] = (clean_root - frames.centres[pick]) / (scale * settings.coordinate_scale_cm)
    target = np.einsum("ab,tjb->tja", frames.turns[pick], target).reshape(len(clean), -1)
    return inputs[pick], target.astype(np.float32)


def epoch_windows(takes: list[TrainingTake], window: int, hop: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """(take index, start) pairs covering every take with a random phase, shuffled."""
    pairs = []
    for i, take in enumerate(takes):
        last = max(0, len(take.positions) - window)
        phase = int(rng.integers(0, hop))
        pairs += [(i, min(s, last)) for s in range(phase, last + hop, hop)]
    order = rng.permutation(len(pairs))
    return [pairs[k] for k in order]
