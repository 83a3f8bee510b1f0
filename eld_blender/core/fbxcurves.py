"""An armature's take as FBX animation curves (pure numpy): what Blender's FBX exporter bakes.

Blender's exporter writes each bone's ``Lcl Translation`` and ``Lcl Rotation`` as the bone's pose
relative to its parent bone (the inverse of the parent's armature-space matrix times its own; a
root bone's own armature-space matrix), the rotation as XYZ Euler angles in degrees, and key times
in FBX time units from the take's first frame. Worked out here for every frame at once, from the
local transforms the add-on reads, instead of setting the scene to each frame as the exporter does.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .rotations import matmul3, matrix_to_euler
from .skeleton import Skeleton, forward_kinematics

#: FBX time units in a second
KTIME_PER_SECOND = 46_186_158_000


def key_times(n_frames: int, fps: float) -> npt.NDArray[np.int64]:
    """(frames,) FBX key times of a take's frames from its first, as the exporter rounds them."""
    return (np.arange(n_frames, dtype=np.float64) / fps * KTIME_PER_SECOND).astype(np.int64)


def bone_curves(
    skeleton: Skeleton,  # armature space, as blender_io.armature_rig reads it
    rotations: npt.NDArray,  # (frames, bones, 3, 3) local rotations
    translations: npt.NDArray,  # (frames, bones, 3) local translations
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(frames, bones, 3) FBX locations and (frames, bones, 3) XYZ Euler degrees of every bone,
    each curve continuous over the take (no 360-degree jumps)."""
    heads, world = forward_kinematics(skeleton, np.asarray(rotations, dtype=np.float64), translations)
    locations = np.empty(heads.shape)
    angles = np.empty(heads.shape)
    for j, p in enumerate(skeleton.parents):  # loops over bones, vectorised over frames
        if p < 0:
            local, locations[:, j] = world[:, j], heads[:, j]
        else:
            inverse = np.swapaxes(world[:, p], -1, -2)
            local = matmul3(inverse, world[:, j])
            locations[:, j] = np.einsum("fij,fj->fi", inverse, heads[:, j] - heads[:, p])
        principal = matrix_to_euler(local, "XYZ")
        angles[:, j] = np.rad2deg(matrix_to_euler(local, "XYZ", np.unwrap(principal, axis=0)))
    return locations, angles


def held(values: npt.NDArray) -> bool:
    """Whether a curve keeps one value (to float32's rounding): the exporter writes such a curve
    with its first and last key only."""
    values = np.asarray(values, dtype=np.float64)
    return bool(np.ptp(values) <= 4e-7 * (1.0 + np.abs(values).max()))
