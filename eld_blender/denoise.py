"""The worker behind the operator and the batch: denoise one armature's action in place.

Like Blender's ``import_bvh.load``, it takes keyword-only options and a ``report`` callable, so it
runs the same inside an operator, from ``batch.py`` and from tests. Everything is computed before
anything is written; a failure raises :class:`DenoiseError` and leaves the action as it was.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass

import bpy
import numpy as np

from . import blender_io
from .core.cleanup import MIN_FRAMES, CleanupError, CleanupOptions, clean_take
from .core.jointmaps import JointMapError, joint_map_from_names, require_enough_joints
from .core.jointset import BonePoint, JointMap, ResolvedJointMap
from .inference import ModelError, load_model

RANGE_MODES = ("ACTION", "SCENE", "CUSTOM")
#: Read-path reasons that make writing wrong: Blender would change the written keys again.
WRITE_BLOCKERS = ("constraints", "drivers", "the action is blended", "muted curves", "non-default inheritance",
                  "scale")  # fmt: skip


class DenoiseError(RuntimeError):
    """Why a denoise could not run; the action is unchanged."""


def joint_map_for(obj: bpy.types.Object, preset: str = "AUTO") -> JointMap:
    """The joint map an armature uses: "AUTO" (best preset), a preset name, or "CUSTOM" (stored on it)."""
    if preset == "CUSTOM":
        items = obj.data.eld_joint_map
        if not len(items):
            raise DenoiseError("the armature has no custom joint map: fill it from a preset first")
        points = {i.joint: BonePoint(i.bone, "tail" if i.use_tail else "head") for i in items if i.bone}
        return JointMap(points, name="custom")
    try:
        return joint_map_from_names([b.name for b in obj.data.bones], preset)
    except JointMapError as exc:
        raise DenoiseError(str(exc)) from exc


def model_path(model: str, custom_model_path: str = "") -> str:
    if model == "CUSTOM":
        if not custom_model_path:
            raise DenoiseError("no custom model file is set in the add-on preferences")
        return bpy.path.abspath(custom_model_path)
    return model


@dataclass
class _Prepared:
    first: int
    last: int
    rig: blender_io.Rig
    resolved: ResolvedJointMap
    take: blender_io.Take
    denoiser: object


def _prepare(obj, *, model, custom_model_path, threads, frame_range, frame_start, frame_end, joint_map,
             force_evaluated=False) -> _Prepared:  # fmt: skip
    """Checks and reads shared by the denoise and the analysis: the range, the map, the take, the model."""
    if obj is None or obj.type != "ARMATURE":
        raise DenoiseError("select an armature (it is not the active object)")
    if obj.animation_data is None or obj.animation_data.action is None:
        raise DenoiseError(f"armature {obj.name!r} has no action to denoise")
    if frame_range not in RANGE_MODES:
        raise DenoiseError(f"frame range must be one of {RANGE_MODES}")
    first, last = blender_io.frame_range(obj, frame_range, (frame_start, frame_end))
    if last - first + 1 < MIN_FRAMES:
        raise DenoiseError(f"the range {first}-{last} has fewer than {MIN_FRAMES} frames: nothing to clean")
    rig = blender_io.armature_rig(obj)
    try:
        resolved = joint_map_for(obj, joint_map).resolve(rig.bone_names)
        require_enough_joints(resolved, obj.name)
    except JointMapError as exc:
        raise DenoiseError(str(exc)) from exc
    take = blender_io.read_take(obj, first, last, force_evaluated=force_evaluated, threads=threads)
    denoiser = load_model(model_path(model, custom_model_path), threads)
    return _Prepared(first, last, rig, resolved, take, denoiser)


def _fps() -> float:
    render = bpy.context.scene.render
    return render.fps / render.fps_base


def denoise_armature(
    obj: bpy.types.Object,
    *,
    model: str = "eld",
    custom_model_path: str = "",
    threads: int = 0,
    strength: float = 1.0,
    frame_range: str = "ACTION",
    frame_start: int = 1,
    frame_end: int = 250,
    only_selected: bool = False,
    fill_gaps: bool = True,
    enforce_bone_lengths: bool = True,
    keep_original: bool = True,
    joint_map: str = "AUTO",
    force_evaluated: bool = False,
    report: Callable[[set, str], None] | None = None,
    progress: Callable[[str, float], None] | None = None,
    results: list | None = None,
) -> dict:
    """Denoise ``obj``'s action over the frame range; returns the summary (also stored on the object).
    With ``results`` (a list), the :class:`~.core.cleanup.CleanupResult` is appended to it."""
    started = time.perf_counter()
    report = report or (lambda kind, message: print(f"{next(iter(kind))}: {message}"))
    progress = progress or (lambda stage, fraction: None)
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def stage(name: str, fraction: float) -> None:
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - clock[0]
        clock[0] = now
        progress(name, fraction)

    try:
        if obj is not None and obj.animation_data is not None and obj.animation_data.action is not None:
            blender_io.check_writable(obj)
        progress("read", 0.0)
        ready = _prepare(
            obj, model=model, custom_model_path=custom_model_path, threads=threads, frame_range=frame_range,
            frame_start=frame_start, frame_end=frame_end, joint_map=joint_map, force_evaluated=force_evaluated,
        )  # fmt: skip
        stage("read", 0.2)
        rig, resolved, take = ready.rig, ready.resolved, ready.take
        blocking = [r for r in take.reasons if r.startswith(WRITE_BLOCKERS)]
        if blocking:
            raise DenoiseError(
                f"{'; '.join(blocking)}: Blender would change the written keys again through these. Bake "
                "the action (Pose > Animation > Bake Action, visual keying), or disable or clear them first"
            )
        bones = [int(b) for b in np.unique(resolved.bone_index[resolved.mapped])]  # what solve_pose turns
        if only_selected:
            chosen = blender_io.selected_bone_names(obj)
            bones = [k for k in bones if rig.bone_names[k] in chosen]
            if not bones:
                raise DenoiseError("no mapped bone is selected (turn off Selected Bones Only, or select bones)")

        def cleanup_progress(name: str) -> None:
            fractions = {"detect": 0.25, "infer": 0.6, "enforce": 0.65, "solve": 0.85, "measure": 0.9}
            progress(name, fractions.get(name, 0.5))

        result = clean_take(
            rig.skeleton,
            take.rotations,
            take.translations,
            resolved,
            ready.denoiser,
            CleanupOptions(
                strength=strength, fill_gaps=fill_gaps, enforce_bone_lengths=enforce_bone_lengths, threads=threads
            ),
            root_matrix=take.root_matrix,
            missing_keys=take.missing_joints(resolved),
            progress=cleanup_progress,
            first_frame=ready.first,
            free_joints=set(bones) if only_selected else None,
            fps=_fps() / take.frame_step,  # a take scaled to the scene's rate on import: its own rate
        )
        clock[0] = time.perf_counter()
        if results is not None:
            results.append(result)
        timings.update(result.summary.pop("seconds"))
        summary = dict(result.summary)
        summary.update(
            armature=obj.name,
            action=obj.animation_data.action.name,
            frame_start=ready.first,
            frame_end=ready.last,
            frame_step=take.frame_step,
            read_path=take.path,
            model=f"{ready.denoiser.name} {ready.denoiser.version}",
            joint_map=joint_map,
        )

        # The plan needs the rotation values as read, not the matrices: let them go (155 MB at 100,000 frames).
        take.rotations = take.translations = None
        write_location = [k for k in bones if rig.skeleton.parents[k] < 0]
        plans = blender_io.plan_write(
            obj, take, result.rotations, result.translations, bones, write_location, threads=threads
        )
        stage("plan", 0.95)

        action = obj.animation_data.action
        if action.users > 1 + int(action.use_fake_user):
            report({"WARNING"}, f"action {action.name!r} has {action.users} users: all of them change")
        fresh_copy = None
        if keep_original and (obj.eld_original_action is None or obj.eld_cleaned_action != action):
            fresh_copy = blender_io.keep_original(obj)  # the first original of this action is kept
        try:
            blender_io.apply_write(obj, plans)
        except Exception as exc:  # Blender refused a new F-curve: nothing was written
            if fresh_copy is not None:
                bpy.data.actions.remove(fresh_copy)
            raise DenoiseError(f"writing the keys failed, nothing was changed: {exc}") from exc
        if fresh_copy is not None:
            obj.eld_original_action, obj.eld_cleaned_action = fresh_copy, action
        stage("write", 1.0)
        summary["bones_written"] = len(bones)
        summary["keys_written"] = int(sum(len(p.co) for p in plans))
        summary["original_action"] = obj.eld_original_action.name if obj.eld_original_action else ""
        summary["seconds"] = time.perf_counter() - started
        summary["timings"] = timings
        obj.eld_last_summary = json.dumps(summary)
        return summary
    except (blender_io.ReadError, CleanupError, ModelError) as exc:
        raise DenoiseError(str(exc)) from exc


def analyse_armature(
    obj: bpy.types.Object,
    *,
    model: str = "eld",
    custom_model_path: str = "",
    threads: int = 0,
    frame_range: str = "ACTION",
    frame_start: int = 1,
    frame_end: int = 250,
    joint_map: str = "AUTO",
    **_unused,
) -> dict:
    """What a denoise would find (jitter, gaps, spikes per mapped bone), changing nothing."""
    from .core.cleanup import analyse_take

    try:
        ready = _prepare(
            obj, model=model, custom_model_path=custom_model_path, threads=threads, frame_range=frame_range,
            frame_start=frame_start, frame_end=frame_end, joint_map=joint_map,
        )  # fmt: skip
    except (blender_io.ReadError, ModelError) as exc:
        raise DenoiseError(str(exc)) from exc
    rig, take = ready.rig, ready.take
    found = analyse_take(
        rig.skeleton, take.rotations, take.translations, ready.resolved, ready.denoiser.body_scale,
        take.root_matrix, take.missing_joints(ready.resolved), rig.bone_names,
    )  # fmt: skip
    found.update(armature=obj.name, fps=_fps() / take.frame_step, frame_step=take.frame_step, read_path=take.path)
    return found


def _jitter_words(summary: dict) -> str:
    jitter, share = summary.get("jitter_cm"), summary.get("jitter_share", 1.0)
    if jitter is None:
        return ""
    if share <= 0.0:
        return f"jitter {jitter:.2f} cm, too little to remove, motion kept; "
    return f"jitter {jitter:.2f} cm{f', {share:.0%} of the correction taken' if share < 1.0 else ''}; "


def summary_line(summary: dict) -> str:
    return (
        f"Denoised {summary['frames']} frames of {summary['armature']} at {summary['fps']:.4g} fps in "
        f"{summary['seconds']:.2f} s: {_jitter_words(summary)}mean correction {summary['mean_correction_cm']:.2f} cm, "
        f"max {summary['max_correction_cm']:.2f} cm, "
        f"{summary['gaps_filled']} gap and {summary['spikes_filled']} spike joint-frames filled"
    )
