"""One cleanup of one armature's take, as the operator and the batch run it (pure numpy).

The Blender layer reads an armature into a :class:`Skeleton` in armature space (Blender units),
per-frame local rotations and translations, the object's world matrix and which joints lost their
keys; :func:`clean_take` does the rest and returns new local transforms and a summary. Nothing is
written here: the caller writes the result once, or not at all.

Axes and units: Blender is Z up, the model Y up (as the BVH data it learnt from), so positions are
turned by :data:`Z_UP_TO_Y_UP` on the way in and back on the way out. Sizes are taken care of by
the model's body scale (rest bone lengths against the training subjects'), so any unit works;
reported distances are in cm of that reference body (a rig in cm, as CMU BVH imports are, reports
plain cm).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import numpy.typing as npt

from .blocks import frame_blocks, map_blocks
from .contacts import FOOT_POINTS, contact_frames, runs
from .detect import FAULT_KINDS, SPIKE_MIN_JUMP_CM, bone_length_violations, detect_spikes, find_faults, jitter_cm
from .geometry import project_bone_lengths, solve_pose
from .jointset import MODEL_JOINTS, MODEL_PARENTS, ResolvedJointMap
from .metrics import contact_slides_cm
from .normalize import bone_lengths, rest_bone_lengths
from .options import DenoiseOptions
from .rates import FrameRateError, check_fps
from .rotations import lengths
from .skeleton import Skeleton, forward_kinematics, tail_positions

#: Blender world (Z up) -> model axes (Y up): (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


#: Fewer frames than this give no motion to clean (the operator and the batch both refuse them)
MIN_FRAMES = 3


class CleanupError(ValueError):
    """The take cannot be cleaned as asked; the message says why and what to do."""


@dataclass
class CleanupResult:
    rotations: npt.NDArray[np.float64]  # (frames, bones, 3, 3) new local rotations
    translations: npt.NDArray[np.float64]  # (frames, bones, 3) new local translations
    original_positions: npt.NDArray[np.float64]  # (frames, 22, 3) model joints before, world, Blender units
    cleaned_positions: npt.NDArray[np.float64]  # (frames, 22, 3) model joints after solving
    missing: npt.NDArray[np.bool_]  # (frames, 22) what went in as missing
    summary: dict = field(default_factory=dict)


def model_joint_positions(
    skeleton: Skeleton,
    rotations: npt.NDArray,
    translations: npt.NDArray,
    joint_map: ResolvedJointMap,
    root_matrix: npt.NDArray | None = None,
) -> npt.NDArray[np.float64]:
    """(frames, 22, 3) world positions of the mapped model joints (Blender axes), NaN if unmapped."""
    return _model_joints_and_pose(skeleton, rotations, translations, joint_map, root_matrix)[0]


#: Most frames in one block of the pose stages (forward kinematics and the solve): their per-bone
#: loops cost the same per block whatever its length, and two blocks of 5,000 frames side by side
#: solve a 10,000-frame take a third faster than four of 2,500 (docs/RESULTS.md, "Speed").
POSE_BLOCK_FRAMES = 5120

#: Takes up to this many frames keep their armature-space pose from the first pass for the solve
#: (saves a second forward kinematics); longer ones recompute it per block, to bound memory.
POSE_CACHE_FRAMES = 20_000


def _model_joints_and_pose(
    skeleton, rotations, translations, joint_map, root_matrix, keep_pose: bool = False, blocks=None
):
    """World model joints (frames, 22, 3) and, with ``keep_pose``, the armature-space pose per block
    (of the bones that place the model joints: NaN for the others). One block after another: the
    per-joint products are short elementwise loops that hold the GIL between them, so a second
    thread only slows them."""
    out = np.empty((len(rotations), len(joint_map.bone_index), 3))
    top = np.eye(4) if root_matrix is None else np.asarray(root_matrix, dtype=np.float64)
    used = joint_map.bones_used(skeleton.parents)

    def work(block: slice):
        heads, world_rot = forward_kinematics(skeleton, rotations[block], translations[block], joints=used)
        points = joint_map.gather(heads, tail_positions(skeleton, heads, world_rot))
        out[block] = points @ top[:3, :3].T + top[:3, 3]
        return (heads, world_rot) if keep_pose else None

    blocks = frame_blocks(len(rotations)) if blocks is None else blocks
    return out, [work(block) for block in blocks]


def rest_lengths_for(
    skeleton: Skeleton, joint_map: ResolvedJointMap, root_matrix: npt.NDArray | None = None
) -> npt.NDArray[np.float64]:
    """(22,) the rig's rest bone lengths between model joints, world units; NaN where unmapped."""
    eye = np.broadcast_to(np.eye(3), (1, skeleton.n_joints, 3, 3))
    rest = model_joint_positions(skeleton, eye, np.zeros((1, skeleton.n_joints, 3)), joint_map, root_matrix)[0]
    return rest_bone_lengths(rest)


def _most_changed(
    change_cm: npt.NDArray, joint_map: ResolvedJointMap, bone_names, frame_of: Callable, found: dict
) -> list:
    """Per mapped joint's bone: RMS and max change of its position (cm), the frame of the max and
    the frames it had a fault repaired on; those with faults first (most fault frames first), then
    the most changed."""
    faulty = fault_mask(found)
    out = []
    for column, m in enumerate(np.flatnonzero(joint_map.mapped)):
        values = change_cm[:, column]
        worst = int(np.argmax(values)) if len(values) else 0
        bone = bone_names[joint_map.bone_index[m]]
        out.append({
            "joint": MODEL_JOINTS[m],
            "bone": bone,
            "end": "tail" if joint_map.use_tail[m] else "head",
            "rms_cm": float(np.sqrt(np.mean(values**2))) if len(values) else 0.0,
            "max_cm": float(values[worst]) if len(values) else 0.0,
            "max_frame": frame_of(worst),
            "fault_frames": int(faulty[:, m].sum()),
        })  # fmt: skip
    return sorted(out, key=lambda b: (-b["fault_frames"], -b["rms_cm"]))


def _bone_length_error(positions: npt.NDArray, rest_lengths: npt.NDArray) -> float:
    """Mean |bone length - rest length| over the mapped bones and frames, world units."""
    bones = (MODEL_PARENTS >= 0) & np.isfinite(rest_lengths)
    values = np.abs(bone_lengths(positions) - rest_lengths)[:, bones]
    return float(np.nanmean(values)) if np.isfinite(values).any() else 0.0


class StageTimer:
    """Seconds per stage, each stage ending where the next begins; ``progress`` hears each name."""

    def __init__(self, progress: Callable[[str], None] | None = None):
        self.seconds: dict[str, float] = {}
        self.progress = progress
        self._clock = time.perf_counter()

    def restart(self) -> None:
        self._clock = time.perf_counter()

    def __call__(self, name: str) -> None:
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self._clock
        self._clock = now
        if self.progress is not None:
            self.progress(name)


@dataclass
class _Found:
    """What the detect stage hands on: the take's model joints and what is missing from them."""

    world: npt.NDArray  # (frames, 22, 3) model joints, Blender world axes, NaN where unmapped
    poses: list  # per frame block: the armature-space pose, or None (recomputed in the solve)
    rest_lengths: npt.NDArray  # (22,) world units
    positions: npt.NDArray  # (frames, 22, 3) the model's axes
    missing_keys: npt.NDArray[np.bool_]  # (frames, 22)
    missing: npt.NDArray[np.bool_]  # (frames, 22) what goes in as missing
    found: dict  # kind ("spikes", "stretched", FAULT_KINDS) -> (frames, 22) what detection added to missing
    cm_per_unit: float


def _check(n_frames: int, joint_map: ResolvedJointMap, options: DenoiseOptions, fps: float) -> float:
    try:
        fps = check_fps(fps)
    except FrameRateError as exc:
        raise CleanupError(str(exc)) from None
    if n_frames < MIN_FRAMES:
        raise CleanupError(f"the take has {n_frames} frames, fewer than {MIN_FRAMES}: nothing to clean")
    if joint_map.mapped.sum() < 2 or not joint_map.mapped[0]:
        raise CleanupError(
            "the joint map must map the hips and at least one more joint; "
            f"missing: {', '.join(joint_map.missing) or 'none'}"
        )
    return fps


def _detect(skeleton, rotations, translations, joint_map, denoiser, options, root_matrix, missing_keys, blocks,
            frame_of, fps) -> _Found:  # fmt: skip
    """The model joints, and what goes in as missing: lost keys, unmapped joints, (Fill Gaps)
    spikes and stretched bones and (Repair Faults) what a body cannot do."""
    n_frames = len(rotations)
    world, poses = _model_joints_and_pose(
        skeleton, rotations, translations, joint_map, root_matrix, n_frames <= POSE_CACHE_FRAMES, blocks
    )
    rest_lengths = rest_lengths_for(skeleton, joint_map, root_matrix)
    positions = world @ Z_UP_TO_Y_UP.T
    missing_keys = np.zeros((n_frames, len(MODEL_JOINTS)), bool) if missing_keys is None else missing_keys
    missing = missing_keys | ~joint_map.mapped[None]
    cm_per_unit = 1.0 / denoiser.body_scale(rest_lengths)
    found = detect_faults(
        positions, missing, rest_lengths, cm_per_unit, options.threads, fps=fps if options.repair_faults else None,
        spikes=options.fill_gaps,
    )  # fmt: skip
    for mask in found.values():
        missing = missing | mask
    if not options.fill_gaps and (missing_keys & joint_map.mapped[None]).any():
        frames = np.flatnonzero(missing_keys.any(axis=1))
        raise CleanupError(
            f"{len(frames)} frames have missing or NaN keys (the first is frame {frame_of(frames[0])}); "
            "turn on Fill Gaps to let the model fill them"
        )
    if missing[:, 0].all():
        raise CleanupError("the hips have no usable keys in this range")
    return _Found(world, poses, rest_lengths, positions, missing_keys, missing, found, cm_per_unit)


def _infer(found: _Found, denoiser, options: DenoiseOptions, fps: float) -> tuple[npt.NDArray, float, float]:
    """(cleaned positions, the share of the correction taken, the take's jitter in cm)."""
    return denoiser.gated_denoise(
        found.positions, found.missing, found.rest_lengths, enforce_bone_lengths=options.enforce_bone_lengths, fps=fps,
        keep_foot_contacts=options.keep_foot_contacts,
    )  # fmt: skip


def _apply_strength(cleaned: npt.NDArray, found: _Found, joint_map: ResolvedJointMap, options) -> npt.NDArray:
    """The seen joints moved ``strength`` of the way; unmapped joints have nothing to aim for."""
    if options.strength < 1.0:
        known = ~found.missing[..., None] & np.isfinite(found.positions)
        cleaned = np.where(known, found.positions + options.strength * (cleaned - found.positions), cleaned)
        if options.enforce_bone_lengths:
            cleaned = project_bone_lengths(cleaned, found.rest_lengths, free=found.missing)
    cleaned[:, ~joint_map.mapped] = np.nan  # those bones keep their rotations
    return cleaned


def _solve(skeleton, rotations, translations, targets, joint_map, root_matrix, poses, blocks, free_joints, threads):
    """New local transforms that put the joints on ``targets`` (world), and the joints they give."""
    new_rot, new_trans = np.empty_like(rotations), np.empty_like(translations)
    result_world = np.empty((len(rotations), len(MODEL_JOINTS), 3))
    top = np.eye(4) if root_matrix is None else np.asarray(root_matrix, dtype=np.float64)

    def solve(number: int) -> None:
        block = blocks[number]
        new_rot[block], new_trans[block], heads, world_rot = solve_pose(
            skeleton, rotations[block], translations[block], targets[block], joint_map, top, return_pose=True,
            original_pose=poses[number], free_joints=free_joints,
        )  # fmt: skip
        points = joint_map.gather(heads, tail_positions(skeleton, heads, world_rot))  # armature space
        result_world[block] = points @ top[:3, :3].T + top[:3, 3]

    map_blocks(solve, list(range(len(blocks))), threads)
    return new_rot, new_trans, result_world


def _measure(found: _Found, result_world, joint_map, skeleton, fps, share, jitter, frame_of) -> dict:
    change = lengths(result_world - found.world)[:, joint_map.mapped]  # (frames, mapped joints)
    change = np.where(np.isfinite(change), change, 0.0)
    cm = found.cm_per_unit
    return {
        "frames": int(len(result_world)),
        "fps": float(fps),
        "jitter_cm": jitter if np.isfinite(jitter) else None,  # the median joint's, before
        "jitter_share": share,  # how much of the model's correction the seen joints took
        "joints_mapped": int(joint_map.mapped.sum()),
        "joints_missing": list(joint_map.missing),
        "gaps_filled": int((found.missing_keys & joint_map.mapped[None]).sum()),
        "spikes_filled": int(found.found["spikes"].sum()),
        "bone_length_violations": int(found.found["stretched"].sum()),
        **fault_counts(found.found),
        "mean_correction_cm": float(change.mean() * cm) if change.size else 0.0,
        "max_correction_cm": float(change.max() * cm) if change.size else 0.0,
        "bone_length_error_before_cm": _bone_length_error(found.world, found.rest_lengths) * cm,
        "bone_length_error_after_cm": _bone_length_error(result_world, found.rest_lengths) * cm,
        "cm_per_unit": float(cm),
        "bones": _most_changed(change * cm, joint_map, skeleton.joint_names, frame_of, found.found),
        **_feet(found.world, result_world, joint_map, cm, fps),
    }


def _feet(world_before, world_after, joint_map: ResolvedJointMap, cm: float, fps: float) -> dict:
    """The foot contacts found on the cleaned take (frames per foot) and the foot skate (cm a frame)
    on them before and after; nothing where a foot point is not mapped."""
    points = [j for pair in FOOT_POINTS.values() for j in pair]
    if not joint_map.mapped[points].all():
        return {}
    before, after = (w @ Z_UP_TO_Y_UP.T * cm for w in (world_before, world_after))
    contacts = contact_frames(after, fps)
    slides_before, slides_after = (contact_slides_cm(p, contacts, fps) for p in (before, after))
    return {
        "foot_contact_frames": {foot: int((contacts[a] | contacts[t]).sum()) for foot, (a, t) in FOOT_POINTS.items()},
        "foot_skate_before_cm": float(slides_before.mean()) if len(slides_before) else None,
        "foot_skate_after_cm": float(slides_after.mean()) if len(slides_after) else None,
    }


def clean_take(
    skeleton: Skeleton,
    rotations: npt.NDArray,  # (frames, bones, 3, 3) local rotations, finite
    translations: npt.NDArray,  # (frames, bones, 3) local translations, finite
    joint_map: ResolvedJointMap,
    denoiser,  # an inference.Denoiser: .gated_denoise and .body_scale
    options: DenoiseOptions | None = None,  # strength, fill_gaps, enforce_bone_lengths and threads are used
    root_matrix: npt.NDArray | None = None,  # (4, 4) the armature object's world matrix
    missing_keys: npt.NDArray[np.bool_] | None = None,  # (frames, 22) joints whose keys were missing or NaN
    progress: Callable[[str], None] | None = None,
    first_frame: int = 0,  # the scene frame of row 0, for messages
    frame_step: float = 1.0,  # scene frames between rows (a take whose time the import scaled)
    free_joints: set[int] | None = None,  # skeleton joints the cleanup may change (None: every mapped one)
    fps: float = 120.0,  # the take's frame rate
) -> CleanupResult:
    """Denoise one take: detect -> infer -> enforce (strength) -> solve -> measure. A take with no
    jitter to remove keeps its motion (see Denoiser.gated_denoise)."""
    options = options or DenoiseOptions()
    fps = _check(len(rotations), joint_map, options, fps)
    frame_of = partial(scene_frame, first_frame, frame_step)
    stage = StageTimer(progress)
    blocks = frame_blocks(len(rotations), options.threads, most=POSE_BLOCK_FRAMES)
    found = _detect(skeleton, rotations, translations, joint_map, denoiser, options, root_matrix, missing_keys,
                    blocks, frame_of, fps)  # fmt: skip
    stage("detect")
    cleaned, share, jitter = _infer(found, denoiser, options, fps)
    stage("infer")
    targets = _apply_strength(cleaned, found, joint_map, options) @ Z_UP_TO_Y_UP
    del cleaned
    found.positions = None  # long takes: two (frames, 22, 3) arrays fewer held through the solve
    stage("enforce")
    new_rot, new_trans, result_world = _solve(
        skeleton, rotations, translations, targets, joint_map, root_matrix, found.poses, blocks, free_joints,
        options.threads,
    )  # fmt: skip
    del targets
    found.poses = None
    stage("solve")
    summary = _measure(found, result_world, joint_map, skeleton, fps, share, jitter, frame_of)
    stage("measure")
    summary["seconds"] = stage.seconds
    return CleanupResult(new_rot, new_trans, found.world, result_world, found.missing, summary)


def detect_faults(
    positions: npt.NDArray,  # (frames, 22, 3) model joints, NaN where missing
    missing: npt.NDArray[np.bool_],  # (frames, 22) already known to be missing
    rest_lengths: npt.NDArray,  # (22,) in the positions' units
    cm_per_unit: float = 1.0,
    threads: int = 1,
    check_bone_lengths: bool = True,
    fps: float | None = None,  # the take's rate; None: no faults looked for (Repair Faults off)
    spikes: bool = True,  # spikes and stretched bones looked for (Fill Gaps)
) -> dict[str, npt.NDArray[np.bool_]]:
    """What detection adds to ``missing``: kind -> (frames, 22), none marking a joint already
    missing. "spikes" and "stretched" bones (Fill Gaps; the two checks side by side), then the
    faults of FAULT_KINDS (core.detect.find_faults) on what is left, with ``fps``."""
    none = np.zeros_like(missing)
    checks = [lambda: detect_spikes(positions, min_jump=SPIKE_MIN_JUMP_CM / cm_per_unit)] if spikes else []
    if spikes and check_bone_lengths:
        checks.append(lambda: bone_length_violations(positions, rest_lengths))
    done = map_blocks(lambda check: check() & ~missing, checks, threads)
    found = {"spikes": done[0] if done else none, "stretched": done[1] if len(done) > 1 else none}
    if fps is not None:
        seen = ~(missing | found["spikes"])
        seen_positions = np.swapaxes(positions, 0, 1).copy()  # joint-major as the finders work (detect.joint_major)
        seen_positions[~seen.T] = np.nan
        faults = find_faults(np.swapaxes(seen_positions, 0, 1), fps, cm_per_unit)
        found.update({kind: mask & ~missing for kind, mask in faults.items()})
    return found


def fault_mask(found: dict) -> npt.NDArray[np.bool_]:
    """(frames, 22) where any fault of FAULT_KINDS went in as missing (none where none were looked for)."""
    masks = [found[kind] for kind in FAULT_KINDS if kind in found]
    return np.logical_or.reduce(masks) if masks else np.zeros_like(found["spikes"])


def scene_frame(first_frame: int, frame_step: float, row: int) -> int | float:
    """The scene frame of a take's ``row``: whole where it falls on one (to 0.01 where not)."""
    frame = first_frame + int(row) * frame_step
    return int(round(frame)) if abs(frame - round(frame)) < 1e-6 else round(frame, 2)


def fault_runs(frames: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) of each run of True in a (frames,) mask."""
    starts, stops = runs(frames)
    return list(zip(starts.tolist(), (stops - 1).tolist(), strict=True))


def fault_counts(found: dict) -> dict:
    """The summary's fault counts: per kind the faults found (runs of frames with one), and the
    frames with any fault repaired."""
    return {
        "faults_found": {kind: len(fault_runs(found[kind].any(axis=1))) for kind in FAULT_KINDS if kind in found},
        "fault_frames_repaired": int(fault_mask(found).any(axis=1).sum()),
    }


def analyse_take(
    skeleton: Skeleton,
    rotations: npt.NDArray,
    translations: npt.NDArray,
    joint_map: ResolvedJointMap,
    body_scale: Callable[[npt.NDArray], float],
    root_matrix: npt.NDArray | None = None,
    missing_keys: npt.NDArray[np.bool_] | None = None,
    bone_names: tuple[str, ...] | None = None,
    fps: float | None = None,  # the take's rate; None: no faults looked for
    first_frame: int = 0,  # the scene frame of row 0, for the faults' frames
    frame_step: float = 1.0,  # scene frames between rows
) -> dict:
    """What a cleanup would find, without cleaning: per mapped joint its bone, jitter (cm), frames
    with missing keys, spikes, stretched bones and (with ``fps``) its faults by kind with their
    frames (first, last); nothing is changed."""
    frame_of = partial(scene_frame, first_frame, frame_step)
    world = model_joint_positions(skeleton, rotations, translations, joint_map, root_matrix)
    rest_lengths = rest_lengths_for(skeleton, joint_map, root_matrix)
    cm_per_unit = 1.0 / body_scale(rest_lengths)
    positions = world @ Z_UP_TO_Y_UP.T
    missing_keys = np.zeros(positions.shape[:2], bool) if missing_keys is None else missing_keys
    found = detect_faults(positions, missing_keys, rest_lengths, cm_per_unit, fps=fps)
    jitter = jitter_cm(np.where(missing_keys[..., None], np.nan, positions), cm_per_unit)
    names = bone_names or skeleton.joint_names
    joints = {}
    for m, bone in enumerate(joint_map.bone_index):
        if bone < 0:
            continue
        faults = {
            kind: [[frame_of(a), frame_of(b)] for a, b in fault_runs(found[kind][:, m])]
            for kind in FAULT_KINDS
            if kind in found and found[kind][:, m].any()
        }
        joints[MODEL_JOINTS[m]] = {
            "bone": names[bone] + (" (tail)" if joint_map.use_tail[m] else ""),
            "jitter_cm": None if not np.isfinite(jitter[m]) else round(float(jitter[m]), 4),
            "gap_frames": int(missing_keys[:, m].sum()),
            "spikes": int(found["spikes"][:, m].sum()),
            "stretched_frames": int(found["stretched"][:, m].sum()),
            "faults": faults,
        }
    return {
        "frames": int(len(positions)),
        "joints_mapped": int(joint_map.mapped.sum()),
        "joints_missing": list(joint_map.missing),
        "gaps_found": int(missing_keys[:, joint_map.mapped].sum()),
        "spikes_found": int(found["spikes"].sum()),
        **fault_counts(found),
        "mean_jitter_cm": float(np.nanmean(jitter)) if np.isfinite(jitter).any() else None,
        "joints": joints,
    }
