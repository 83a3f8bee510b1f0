"""Denoise one armature's action in place: read -> check -> clean -> write.

Like Blender's ``import_bvh.load``, it takes its options (one ``core.options.DenoiseOptions``) and a
``report`` callable, so it runs the same inside the operator, from ``batch.py`` and from tests. The
cleanup itself is ``steps.clean``, which the batch's BVH path calls too. Everything is computed
before anything is written; a failure raises :class:`DenoiseError` and leaves the action as it was.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass

import bpy
import numpy as np

from . import blender_io, steps
from .core.cleanup import MIN_FRAMES, CleanupError, StageTimer
from .core.detect import fault_words
from .core.jointmaps import JointMapError, joint_map_from_names
from .core.jointset import ROOT_JOINT, JointMap, ResolvedJointMap
from .core.keys import reduced_keys
from .core.options import DenoiseOptions
from .inference import ModelError

#: Read-path reasons that make writing wrong: Blender would change the written keys again.
WRITE_BLOCKERS = frozenset(("constraints", "drivers", "blended", "muted", "inheritance", "scale"))
#: How far the progress bar is when each stage has ended.
STAGE_FRACTIONS = {"read": 0.2, "detect": 0.25, "infer": 0.6, "enforce": 0.65, "solve": 0.85, "measure": 0.9,
                   "plan": 0.95, "write": 1.0}  # fmt: skip


class DenoiseError(RuntimeError):
    """Why a denoise could not run; the action is unchanged."""


def joint_map_for(obj: bpy.types.Object, preset: str = "AUTO") -> JointMap:
    """The joint map an armature uses: "AUTO" (best preset), a preset name, or "CUSTOM" (stored on it)."""
    if preset == "CUSTOM":
        points = blender_io.custom_joint_map(obj)
        if not points:
            raise DenoiseError("the armature has no custom joint map: fill it from a preset first")
        return JointMap(points, name="custom")
    try:
        return joint_map_from_names(blender_io.bone_names(obj), preset, blender_io.bone_parents(obj))
    except JointMapError as exc:
        raise DenoiseError(str(exc)) from exc


@dataclass
class _Read:
    take: blender_io.ArmatureTake
    resolved: ResolvedJointMap
    first: int  # the range's first and last scene frames
    last: int


def _read(obj, options: DenoiseOptions) -> _Read:
    """The checks and the read shared by the denoise and the analysis: the range, the map, the take."""
    problem = blender_io.armature_action_problem(obj)
    if problem:
        raise DenoiseError(problem)
    first, last = blender_io.frame_range(obj, options.frame_range, (options.frame_start, options.frame_end))
    if last - first + 1 < MIN_FRAMES:
        raise DenoiseError(f"the range {first}-{last} has fewer than {MIN_FRAMES} frames: nothing to clean")
    rig = blender_io.armature_rig(obj)
    resolved = steps.resolve_joints(
        joint_map_for(obj, options.joint_map), rig.bone_names, obj.name, automatic=options.joint_map == "AUTO"
    )
    bones = resolved.bones_used(rig.skeleton.parents)  # the others place no model joint
    take = blender_io.read_take(obj, first, last, threads=options.threads, bones=bones)
    return _Read(take, resolved, first, last)


def _take_to_clean(obj, read: _Read) -> steps.TakeToClean:
    take = read.take
    fps = blender_io.scene_fps() / take.frame_step  # a take scaled to the scene's rate on import: its own rate
    return steps.TakeToClean(
        obj.name, take.rig.skeleton, take.rotations, take.translations, fps, read.first, take.root_matrix,
        take.frame_step,
    )  # fmt: skip


def _bones_to_write(obj, read: _Read, options: DenoiseOptions) -> list[int]:
    """The bones the solve turns (the mapped ones), or the selected among them; refused where
    Blender would change the written keys again."""
    blocking = [reason.text for reason in read.take.reasons if reason.code in WRITE_BLOCKERS]
    if blocking:
        raise DenoiseError(
            f"{'; '.join(blocking)}: Blender would change the written keys again through these. Bake "
            "the action (Pose > Animation > Bake Action, visual keying), or disable or clear them first"
        )
    resolved, names = read.resolved, read.take.rig.bone_names
    bones = [int(b) for b in np.unique(resolved.bone_index[resolved.mapped])]
    if options.only_selected:
        chosen = blender_io.selected_bone_names(obj)
        bones = [k for k in bones if names[k] in chosen]
        if not bones:
            raise DenoiseError("no mapped bone is selected (turn off Selected Bones Only, or select bones)")
    return bones


def _reduce_keys(take, result, resolved, in_mode, write_location, options: DenoiseOptions, summary: dict):
    """Reduce Keys: the frames to key, with the largest joint error (cm) and the keys kept in the summary."""
    cm_per_unit = result.summary["cm_per_unit"]
    keep, error = reduced_keys(
        take.rig.skeleton, take.rig.rotation_modes, result.rotations, result.translations, in_mode, write_location,
        resolved, take.root_matrix, options.key_tolerance_cm / cm_per_unit, options.threads,
    )  # fmt: skip
    summary.update(keys_kept_share=float(keep.mean()), reduce_keys_error_cm=error * cm_per_unit)
    return keep


def _write(obj, read: _Read, result, bones: list[int], options: DenoiseOptions, report, stage, summary) -> int:
    """Plan every key, then write them at once (keeping the original first); returns the keys written."""
    take = read.take
    take.rotations = take.translations = None  # the plan needs the values as read, not the matrices
    hips = int(read.resolved.bone_index[ROOT_JOINT])  # its location moves it, under a root bone above it too
    write_location = [k for k in bones if (take.rig.skeleton.parents[k] < 0 or k == hips) and not take.rig.connected[k]]
    in_mode = blender_io.rotations_in_modes(take, result.rotations, bones, threads=options.threads)
    keep = None
    if options.reduce_keys:
        keep = _reduce_keys(take, result, read.resolved, in_mode, write_location, options, summary)
    plans = blender_io.plan_write(obj, take, in_mode, result.translations, bones, write_location, keep=keep)
    stage("plan")
    users = blender_io.other_action_users(obj)
    if users:
        report({"WARNING"}, f"action {blender_io.action_name(obj)!r} has {users + 1} users: all of them change")
    blender_io.write_keys(obj, plans, keep_original=options.keep_original)
    stage("write")
    return int(sum(len(p.co) for p in plans))


def denoise_armature(
    obj: bpy.types.Object,
    options: DenoiseOptions | None = None,
    *,
    report: Callable[[set, str], None] | None = None,
    progress: Callable[[str, float], None] | None = None,
    results: list | None = None,
) -> dict:
    """Denoise ``obj``'s action over the frame range: read -> check -> clean -> write. Returns the
    summary (also stored on the object); with ``results`` (a list), the
    :class:`~.core.cleanup.CleanupResult` is appended to it."""
    options = options or DenoiseOptions()
    started = time.perf_counter()
    report = report or (lambda kind, message: print(f"{next(iter(kind))}: {message}"))
    on_progress = progress or (lambda stage, fraction: None)
    stage = StageTimer(lambda name: on_progress(name, STAGE_FRACTIONS.get(name, 0.5)))
    try:
        blender_io.check_writable(obj)
        on_progress("read", 0.0)
        read = _read(obj, options)
        stage("read")
        bones = _bones_to_write(obj, read, options)
        result = steps.clean(
            _take_to_clean(obj, read), read.resolved, options, missing_keys=read.take.missing_joints(read.resolved),
            free_joints=set(bones) if options.only_selected else None, progress=stage,
        )  # fmt: skip
        stage.restart()
        if results is not None:
            results.append(result)
        summary = dict(result.summary)
        stage.seconds.update(summary.pop("seconds"))
        summary.update(
            armature=obj.name, action=blender_io.action_name(obj), frame_start=read.first,
            frame_end=read.last, frame_step=read.take.frame_step, read_path=read.take.path,
            joint_map=options.joint_map,
        )  # fmt: skip
        summary["keys_written"] = _write(obj, read, result, bones, options, report, stage, summary)
        summary["bones_written"] = len(bones)
        summary["original_action"] = blender_io.original_action_name(obj)
        summary["seconds"] = time.perf_counter() - started
        summary["timings"] = stage.seconds
        blender_io.store_summary(obj, json.dumps(summary))
        return summary
    except (blender_io.ReadError, blender_io.WriteError, CleanupError, JointMapError, ModelError) as exc:
        raise DenoiseError(str(exc)) from exc


def analyse_armature(obj: bpy.types.Object, options: DenoiseOptions | None = None) -> dict:
    """What a denoise would find (jitter, gaps, spikes per mapped bone), changing nothing."""
    options = options or DenoiseOptions()
    try:
        read = _read(obj, options)
        found = steps.analyse(
            _take_to_clean(obj, read), read.resolved, options, read.take.missing_joints(read.resolved),
            read.take.rig.bone_names,
        )  # fmt: skip
    except (blender_io.ReadError, CleanupError, JointMapError, ModelError) as exc:
        raise DenoiseError(str(exc)) from exc
    return dict(found, armature=obj.name, frame_step=read.take.frame_step, read_path=read.take.path)


def _jitter_words(summary: dict) -> str:
    jitter, share = summary.get("jitter_cm"), summary.get("jitter_share", 1.0)
    if jitter is None:
        return ""
    if share <= 0.0:
        kept = "motion kept outside the repairs" if summary.get("fault_frames_repaired") else "motion kept"
        return f"jitter {jitter:.2f} cm, nothing the model would remove, {kept}; "
    return f"jitter {jitter:.2f} cm{f', {share:.0%} of the correction taken' if share < 1.0 else ''}; "


def summary_line(summary: dict) -> str:
    return (
        f"Denoised {summary['frames']} frames of {summary['armature']} at {summary['fps']:.4g} fps in "
        f"{summary['seconds']:.2f} s: {_jitter_words(summary)}mean correction {summary['mean_correction_cm']:.2f} cm, "
        f"max {summary['max_correction_cm']:.2f} cm, "
        f"{summary['gaps_filled']} gap and {summary['spikes_filled']} spike joint-frames filled{_faults_words(summary)}"
        f"{_feet_words(summary)}{_keys_words(summary)}"
    )


def _faults_words(summary: dict) -> str:
    words = fault_words(summary)
    return f"; {words}" if words else ""


def _feet_words(summary: dict) -> str:
    feet = summary.get("foot_contact_frames")
    if feet is None:
        return ""
    if summary.get("foot_skate_after_cm") is None:
        return "; no foot contacts found"
    return (
        f"; feet planted on {feet['left']} and {feet['right']} frames (left, right), foot skate "
        f"{summary['foot_skate_before_cm']:.2f} -> {summary['foot_skate_after_cm']:.2f} cm a frame"
    )


def _keys_words(summary: dict) -> str:
    if "keys_kept_share" not in summary:
        return ""
    return (
        f"; keys reduced to {summary['keys_kept_share']:.0%} of the frames, joints within "
        f"{summary['reduce_keys_error_cm']:.3f} cm"
    )
