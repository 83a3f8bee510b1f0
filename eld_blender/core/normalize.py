"""Rest bone lengths, body-size normalisation and the model's coordinate space (pure numpy).

The training data has one body (every CMU subject retargeted onto it). A rig of other
proportions is brought to that body's size by one scale, the ratio of its summed rest bone
lengths to the reference's over the bones both have; the model then works root-relative, in
units of ``coordinate_scale_cm`` of the reference body, so that coordinates lie in [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .jointset import MODEL_PARENTS, ROOT_JOINT
from .rotations import lengths as vector_lengths

#: Root-relative coordinates of the training body stay within about 110 cm (hands overhead).
DEFAULT_COORDINATE_SCALE_CM = 120.0


def bone_lengths(
    joint_positions: npt.NDArray, parents: npt.NDArray[np.int64] = MODEL_PARENTS
) -> npt.NDArray[np.float64]:
    """(..., joints, 3) -> (..., joints) distance of each joint from its parent (0 for the root)."""
    p = np.maximum(parents, 0)
    lengths = vector_lengths(joint_positions - np.take(joint_positions, p, axis=-2))  # take: C order, 3x faster
    return np.where(parents < 0, 0.0, lengths)


def rest_bone_lengths(rest_positions: npt.NDArray, parents: npt.NDArray[np.int64] = MODEL_PARENTS) -> npt.NDArray:
    """(joints, 3) rest positions -> (joints,) rest lengths; NaN where the joint or its parent is missing."""
    return bone_lengths(rest_positions, parents)


def body_scale(rest_lengths: npt.NDArray, reference_lengths: npt.NDArray) -> float:
    """Size of a rig relative to the reference body: summed rest lengths over the bones both have."""
    both = np.isfinite(rest_lengths) & np.isfinite(reference_lengths) & (reference_lengths > 0)
    if not np.any(both):
        raise ValueError("no bone is mapped in both the rig and the reference body")
    return float(np.sum(rest_lengths[both]) / np.sum(reference_lengths[both]))


@dataclass(frozen=True)
class ModelSpace:
    """Root-relative, size-normalised coordinates in [-1, 1] and back."""

    body_scale: float = 1.0  # rig size / reference size
    coordinate_scale_cm: float = DEFAULT_COORDINATE_SCALE_CM  # reference-body cm that map to 1.0
    root_joint: int = ROOT_JOINT

    def to_model(self, joint_positions: npt.NDArray) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
        """(frames, joints, 3) cm -> model input (frames, joints * 3) and the root trajectory (frames, 3) cm."""
        root = joint_positions[:, self.root_joint, :].copy()
        relative = (joint_positions - root[:, None, :]) / (self.body_scale * self.coordinate_scale_cm)
        return relative.reshape(len(joint_positions), -1).astype(np.float32), root

    def from_model(self, model_values: npt.NDArray, root: npt.NDArray) -> npt.NDArray[np.float64]:
        """Inverse of :meth:`to_model`: (frames, joints * 3) and (frames, 3) -> (frames, joints, 3) cm."""
        relative = np.asarray(model_values, dtype=np.float64).reshape(len(root), -1, 3)
        return relative * (self.body_scale * self.coordinate_scale_cm) + root[:, None, :]
