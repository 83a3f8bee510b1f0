"""Evaluation metrics (pure numpy). Positions are (frames, joints, 3) in cm.

Readings of the paper's formulas:

* RMSE, eq. 5: ``||P_x - P_y||_F / sqrt(d * n)`` with ``d`` the data dimension, i.e. 3 x joints
  coordinates (93 in the paper) and ``n`` frames: the root mean square coordinate error, in cm.
* BLE, eq. 6: ``sum_i |B_i - B~_i| / n``: per frame the bone-length errors are summed over the
  bones, then averaged over the ``n`` frames, in cm.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .contacts import UP, floor_slide_cm
from .jointset import MODEL_PARENTS
from .normalize import bone_lengths


def rmse_cm(predicted: npt.NDArray, truth: npt.NDArray) -> float:
    """Eq. 5: root mean square error over every coordinate of every frame."""
    return float(np.sqrt(np.mean((np.asarray(predicted) - truth) ** 2)))


def masked_rmse_cm(predicted: npt.NDArray, truth: npt.NDArray, missing_mask: npt.NDArray[np.bool_]) -> float:
    """RMSE over the masked (missing) joints' coordinates only; NaN when nothing is masked."""
    if not np.any(missing_mask):
        return float("nan")
    diff = (np.asarray(predicted) - truth)[missing_mask]  # (masked entries, 3)
    return float(np.sqrt(np.mean(diff**2)))


def ble_cm(predicted: npt.NDArray, truth: npt.NDArray, parents: npt.NDArray[np.int64] = MODEL_PARENTS) -> float:
    """Eq. 6: bone-length error summed over bones, averaged over frames."""
    bones = parents >= 0
    err = np.abs(bone_lengths(predicted, parents) - bone_lengths(truth, parents))[:, bones]
    return float(np.mean(np.sum(err, axis=1)))


def mpjpe_cm(predicted: npt.NDArray, truth: npt.NDArray) -> float:
    """Mean per-joint position error: the mean Euclidean distance per joint and frame."""
    return float(np.mean(np.linalg.norm(np.asarray(predicted) - truth, axis=-1)))


def acceleration(joint_positions: npt.NDArray, fps: float) -> npt.NDArray[np.float64]:
    """Second differences, (frames - 2, joints, 3), in cm/s^2."""
    return np.diff(joint_positions, n=2, axis=0) * fps * fps


def accel_error(predicted: npt.NDArray, truth: npt.NDArray, fps: float) -> float:
    """Jitter error: mean Euclidean distance between predicted and true acceleration, in m/s^2."""
    if len(truth) < 3:
        return float("nan")
    diff = acceleration(np.asarray(predicted), fps) - acceleration(np.asarray(truth), fps)
    return float(np.mean(np.linalg.norm(diff, axis=-1)) / 100.0)


def peak_speed_cm_s(joint_positions: npt.NDArray, joints: list[int] | npt.NDArray, fps: float) -> float:
    """Highest speed of the given joints over the take, in cm/s."""
    velocity = np.diff(np.asarray(joint_positions)[:, joints], axis=0) * fps
    return float(np.max(np.linalg.norm(velocity, axis=-1)))


def contact_slides_cm(
    joint_positions: npt.NDArray, contacts: dict[int, npt.NDArray[np.bool_]], fps: float
) -> npt.NDArray[np.float64]:
    """Foot skate: on each contact frame of each foot point (``contacts``: joint -> (frames,), from
    the clean take), how far it moves over the floor per frame (:func:`~.contacts.floor_slide_cm`,
    across the contacts' speed span either side); all points together. Measured over a span so
    that a take's frame-to-frame noise (about 0.4 cm a frame on a clean CMU walk's planted ankle)
    does not count as sliding, and a foot that slides steadily counts in full."""
    slides = [floor_slide_cm(np.asarray(joint_positions)[:, joint], fps)[on] for joint, on in contacts.items()]
    return np.concatenate(slides) if slides else np.zeros(0)


def floor_depths_cm(
    joint_positions: npt.NDArray, contacts: dict[int, npt.NDArray[np.bool_]], floors_cm: dict[int, float]
) -> npt.NDArray[np.float64]:
    """Floor penetration: how far below its floor (``floors_cm``: joint -> the height it rests at in
    the clean take) each foot point is on its contact frames, 0 where it is above, all points together."""
    depths = [np.maximum(0.0, floors_cm[j] - np.asarray(joint_positions)[on, j, UP]) for j, on in contacts.items()]
    return np.concatenate(depths) if depths else np.zeros(0)
