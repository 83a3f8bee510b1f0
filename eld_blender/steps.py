"""One take through the cleanup, whoever read it (no bpy here).

The operator's armature (``denoise.py``) and the batch's BVH file (``batch.process_bvh``) each keep
their own reader and writer; between them both call these steps: check the joint map, then clean
(or analyse) with the model the options name.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .core.cleanup import CleanupResult, analyse_take, clean_take
from .core.jointmaps import require_enough_joints
from .core.jointset import JointMap, ResolvedJointMap
from .core.options import DenoiseOptions
from .core.skeleton import Skeleton
from .inference import load_model


@dataclass
class TakeToClean:
    """A take as read, in the rig's hierarchy order."""

    name: str  # the armature or the file, for messages
    skeleton: Skeleton
    rotations: npt.NDArray  # (frames, bones, 3, 3) local rotations, finite
    translations: npt.NDArray  # (frames, bones, 3) local translations, finite
    fps: float  # the take's own rate
    first_frame: int  # the scene (or file) frame of row 0, for messages
    root_matrix: npt.NDArray | None = None  # (4, 4) the armature object's world matrix
    frame_step: float = 1.0  # scene frames between rows (a take whose time the import scaled)


def resolve_joints(joint_map: JointMap, bone_names, rig_name: str, automatic: bool = False) -> ResolvedJointMap:
    """The map on this rig's bones, refused (JointMapError) with too few joints to clean; the
    message names the preset AUTO chose (``automatic``)."""
    resolved = joint_map.resolve(bone_names)
    require_enough_joints(resolved, rig_name, joint_map.name if automatic else "")
    return resolved


def clean(
    take: TakeToClean,
    resolved: ResolvedJointMap,
    options: DenoiseOptions,
    missing_keys: npt.NDArray[np.bool_] | None = None,  # (frames, 22) joints whose keys were missing or NaN
    free_joints: set[int] | None = None,  # the bones the cleanup may change (None: every mapped one)
    progress: Callable[[str], None] | None = None,
) -> CleanupResult:
    denoiser = load_model(options.model_file, options.threads)
    result = clean_take(
        take.skeleton, take.rotations, take.translations, resolved, denoiser, options, root_matrix=take.root_matrix,
        missing_keys=missing_keys, progress=progress, first_frame=take.first_frame, frame_step=take.frame_step,
        free_joints=free_joints, fps=take.fps,
    )  # fmt: skip
    result.summary["model"] = f"{denoiser.name} {denoiser.version}"
    return result


def analyse(
    take: TakeToClean,
    resolved: ResolvedJointMap,
    options: DenoiseOptions,
    missing_keys: npt.NDArray[np.bool_] | None = None,
    bone_names: tuple[str, ...] | None = None,
) -> dict:
    """What a cleanup would find (jitter, gaps, spikes and faults per mapped bone), changing nothing."""
    denoiser = load_model(options.model_file, options.threads)
    found = analyse_take(
        take.skeleton, take.rotations, take.translations, resolved, denoiser.body_scale, take.root_matrix,
        missing_keys, bone_names, fps=take.fps if options.repair_faults else None, first_frame=take.first_frame,
        frame_step=take.frame_step,
    )  # fmt: skip
    return dict(found, fps=take.fps)
