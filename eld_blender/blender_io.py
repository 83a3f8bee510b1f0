"""The only module that reads or writes Blender data: an armature's take to arrays and back.

Reading has two paths that give the same pose (tested against Blender's evaluated pose):

* fast: every animated channel has a key on every frame of the range and nothing but the keys
  moves the bones (no constraints, drivers, NLA, F-curve modifiers, scale or unusual inheritance).
  The keys are read with ``keyframe_points.foreach_get("co", ...)`` and the pose is computed by
  forward kinematics in numpy.
* evaluated: anything else (sparse keys, gaps, constraints, drivers, NLA). The scene is evaluated
  frame by frame and each bone's armature-space matrix read with one ``foreach_get`` per frame.

Writing computes every F-curve's new keys first, then sets them with ``foreach_set``, once. The
frames and interpolation of existing keys are kept; keys are added only where a dense curve had
gaps (the frames the model filled).

Blender 4.2 and 4.3 keep F-curves in ``Action.fcurves``; 4.4+ in layered actions, where they live
in the channelbag of the object's action slot (5.0 removed ``Action.fcurves``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

import bpy
import numpy as np
import numpy.typing as npt

from .core.blocks import frame_blocks, map_blocks
from .core.cleanup import POSE_CACHE_FRAMES
from .core.fcurves import evaluable, evaluate_curve
from .core.geometry import mode_to_rotations, rotations_to_mode
from .core.jointset import MODEL_JOINTS, BonePoint, JointMap, ResolvedJointMap
from .core.keys import key_handles, slopes_of
from .core.skeleton import Skeleton


class ReadError(ValueError):
    """The armature or its action cannot be read as asked; the message says why."""


_BONE_PATH = re.compile(
    r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.(location|rotation_euler|rotation_quaternion|'
    r"rotation_axis_angle|scale)$"
)
_OBJECT_TRANSFORMS = {
    "location",
    "rotation_euler",
    "rotation_quaternion",
    "rotation_axis_angle",
    "scale",
    "delta_location",
    "delta_rotation_euler",
    "delta_rotation_quaternion",
    "delta_scale",
}
_INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}
#: Rotations, translations and channel values of a take are kept in float32 (keys are float32 in
#: Blender anyway): half the memory of a long take; the maths runs in float64.
ROTATION_DTYPE = np.float32
_HAND_PLACED = (0, 3)  # handle types FREE and ALIGNED (AUTO 1, VECTOR 2, AUTO_CLAMPED 4: Blender places them)
_HANDLE_ALIGNED = 3
#: Keys closer than this (frames) may be merged by ``FCurve.update()`` (it merges them under 0.01)
_MERGED_KEYS_FRAMES = 0.02
_ROTATION_PROPERTY = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
#: A curve is dense (mocap) when this share of its keys are one frame after the previous key: then
#: the frames it skips are gaps (lost markers) to fill and key. Curves simplified by an exporter or
#: keyed by hand skip irregularly and are not dense: the frames between their keys are not missing.
DENSE_SHARE = 0.9


def rotation_property(mode: str) -> str:
    return _ROTATION_PROPERTY.get(mode, "rotation_euler")


def _unescape(name: str) -> str:
    return re.sub(r"\\(.)", r"\1", name)


# --- actions across Blender versions -------------------------------------------------------------


def action_fcurves(obj: bpy.types.Object, action: bpy.types.Action | None = None):
    """The F-curves that animate ``obj`` in its action (a collection, possibly empty), or None."""
    anim = obj.animation_data
    action = action or (anim.action if anim else None)
    if action is None:
        return None
    layers = getattr(action, "layers", None)
    if layers is not None and (len(layers) or not hasattr(action, "fcurves")):
        own = anim is not None and action == anim.action
        slot = anim.action_slot if own else None
        if own and slot is None:
            raise ReadError(f"the action {action.name!r} has no slot for {obj.name!r}: assign one (Action Slot)")
        if slot is None:  # an action not assigned (the kept original): the slot named like the object's
            wanted = getattr(getattr(anim, "action_slot", None), "identifier", None)
            slot = next((s for s in action.slots if s.identifier == wanted), None)
            slot = slot or (action.slots[0] if len(action.slots) else None)
        if slot is None:
            return []
        for layer in layers:
            for strip in layer.strips:
                channelbag = strip.channelbag(slot)
                if channelbag is not None:
                    return channelbag.fcurves
        return []
    return action.fcurves


def _ensure_fcurve_collection(obj: bpy.types.Object, action: bpy.types.Action):
    fcurves = action_fcurves(obj, action)
    if fcurves is not None and not isinstance(fcurves, list):
        return fcurves
    anim = obj.animation_data
    if getattr(anim, "action_slot", None) is None:
        raise ReadError(f"action {action.name!r} has no slot for {obj.name!r}")
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(anim.action_slot, ensure=True).fcurves


def _new_fcurve(fcurves, data_path: str, index: int, group: str):
    params = fcurves.bl_rna.functions["new"].parameters.keys()
    if "group_name" in params:  # 4.5, 5.0
        return fcurves.new(data_path, index=index, group_name=group)
    if "action_group" in params:  # 4.2, 4.3
        return fcurves.new(data_path, index=index, action_group=group)
    curve = fcurves.new(data_path, index=index)  # 4.4
    return curve


def assign_action(obj: bpy.types.Object, action: bpy.types.Action) -> None:
    """Make ``action`` the object's action; on layered actions (4.4+) give it a slot when it got none."""
    anim = obj.animation_data
    anim.action = action
    if hasattr(anim, "action_slot") and anim.action_slot is None and len(action.slots):
        anim.action_slot = action.slots[0]


def action_slot_identifier(obj: bpy.types.Object) -> str:
    """The identifier of the object's action slot ("" before 4.4, where actions have no slots)."""
    return getattr(getattr(obj.animation_data, "action_slot", None), "identifier", "") or ""


def _pose_bones_select() -> bool:
    return "select" in bpy.types.PoseBone.bl_rna.properties  # 5.0+ select pose bones, 4.2-4.5 their bones


def selected_bone_names(obj: bpy.types.Object) -> set[str]:
    """The names of the armature's selected pose bones."""
    if _pose_bones_select():
        return {b.name for b in obj.pose.bones if b.select}
    return {b.name for b in obj.data.bones if b.select}


def select_only_bone(obj: bpy.types.Object, name: str) -> None:
    """Select the bone ``name`` alone and make it the active bone."""
    pose_select = _pose_bones_select()
    for pbone in obj.pose.bones:
        (pbone if pose_select else pbone.bone).select = pbone.name == name
    obj.data.bones.active = obj.data.bones[name]


# --- the armature --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rig:
    """An armature's bones in hierarchy order, as a core :class:`Skeleton` in armature space."""

    skeleton: Skeleton
    bone_names: tuple[str, ...]
    rotation_modes: tuple[str, ...]
    order: npt.NDArray[np.int64]  # (bones,) index into obj.pose.bones of each skeleton joint
    connected: npt.NDArray[np.bool_]  # (bones,) Blender ignores a connected bone's location


def armature_rig(obj: bpy.types.Object) -> Rig:
    bones = obj.data.bones
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    order: list[int] = []
    pending = [i for i, b in enumerate(bones) if b.parent is None]
    while pending:  # breadth first: parents before children
        i = pending.pop(0)
        order.append(i)
        pending.extend(index[c.name] for c in bones[i].children)
    position = {bone: k for k, bone in enumerate(order)}
    rest = np.empty((len(bones), 4, 4))
    bones.foreach_get("matrix_local", rest.reshape(-1))
    rest = rest.transpose(0, 2, 1)[order]  # foreach_get gives column-major matrices
    parents = np.array([-1 if bones[i].parent is None else position[index[bones[i].parent.name]] for i in order])
    offsets = np.empty((len(order), 3))
    rest_rot = np.empty((len(order), 3, 3))
    for k, p in enumerate(parents):
        relative = rest[k] if p < 0 else np.linalg.inv(rest[p]) @ rest[k]
        offsets[k] = relative[:3, 3]
        u, _, vt = np.linalg.svd(relative[:3, :3])  # drop any rest scale
        rest_rot[k] = u @ vt
    lengths = np.array([bones[i].length for i in order])
    tails = np.zeros((len(order), 3))
    tails[:, 1] = lengths
    pose_bones = obj.pose.bones
    skeleton = Skeleton(
        joint_names=tuple(names[i] for i in order),
        parents=parents,
        offsets=offsets,
        rest_rotations=rest_rot,
        rotation_orders=tuple("XYZ" for _ in order),
        rotation_channels=-np.ones((len(order), 3), dtype=np.int64),
        position_channels=-np.ones((len(order), 3), dtype=np.int64),
        channel_names=(),
        tail_offsets=tails,
    )
    return Rig(
        skeleton,
        skeleton.joint_names,
        tuple(pose_bones[i].rotation_mode for i in order),
        np.array(order, dtype=np.int64),
        np.array([bones[i].use_connect for i in order]),
    )


# --- reading a take ------------------------------------------------------------------------------


@dataclass
class ArmatureTake:
    """An armature's take over a frame range, in the rig's hierarchy order."""

    rig: Rig
    frames: npt.NDArray[np.float64]  # (frames,) scene frames of the take's frames (its keys' times)
    rotations: npt.NDArray[np.float32]  # (frames, bones, 3, 3) local rotations (finite)
    translations: npt.NDArray[np.float64]  # (frames, bones, 3) local translations (finite)
    rotation_values: list[npt.NDArray[np.float64]]  # per bone (frames, 3 or 4) in its rotation mode
    root_matrix: npt.NDArray[np.float64]  # (4, 4) object world matrix
    path: str  # "fast" or "evaluated"
    dense_channels: set  # (bone name, property) of dense curves: their gaps are filled with new keys
    missing_rotation: npt.NDArray[np.bool_]  # (frames, bones) no key, or a NaN key, for the bone's rotation
    missing_location: npt.NDArray[np.bool_]  # (frames, bones) ... for its location
    reasons: list[Reason] = field(default_factory=list)  # why the evaluated path was taken
    frame_step: float = 1.0  # scene frames between the take's frames: not 1 where the import scaled its time
    curve_keys: dict = field(default_factory=dict, repr=False)  # (bone, property, index) -> (keys, 2) as read

    def missing_joints(self, joint_map: ResolvedJointMap) -> npt.NDArray[np.bool_]:
        """(frames, 22) model joints whose place is unknown at a frame: in a rig, a joint moves with
        every rotation and location above it, so a bone whose keys are missing there loses its tail
        and every joint below it (a lost thigh rotation loses the knee, the ankle and the foot)."""
        parents = self.rig.skeleton.parents
        head_lost = np.zeros_like(self.missing_rotation)
        for k, p in enumerate(parents):  # hierarchy order: parents first
            head_lost[:, k] = self.missing_location[:, k]
            if p >= 0:
                head_lost[:, k] |= head_lost[:, p] | self.missing_rotation[:, p]
        tail_lost = head_lost | self.missing_rotation
        out = np.zeros((len(self.frames), len(MODEL_JOINTS)), dtype=bool)
        for m, bone in enumerate(joint_map.bone_index):
            if bone >= 0:
                out[:, m] = (tail_lost if joint_map.use_tail[m] else head_lost)[:, bone]
        return out


def frame_range(obj: bpy.types.Object, mode: str, custom: tuple[int, int] = (1, 250)) -> tuple[int, int]:
    """(first, last) frames for "ACTION" (the action's keyed range), "SCENE" or "CUSTOM"."""
    if mode == "SCENE":
        scene = bpy.context.scene
        return int(scene.frame_start), int(scene.frame_end)
    if mode == "CUSTOM":
        first, last = int(custom[0]), int(custom[1])
    else:
        action = obj.animation_data.action
        start, end = action.frame_range
        first, last = int(np.floor(start)), int(np.ceil(end))
    if last < first:
        raise ReadError(f"frame range {first}-{last} is empty")
    return first, last


def curve_keys(fcurve) -> npt.NDArray[np.float32]:
    """(keys, 2) frame and value, as Blender stores them (float32: whole frames are exact)."""
    n = len(fcurve.keyframe_points)
    co = np.empty(2 * n, dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co.reshape(n, 2)


def curve_handles(fcurve) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """(keys, 2) left and (keys, 2) right handles, frame and value, as Blender stores them."""
    n = len(fcurve.keyframe_points)
    left, right = np.empty(2 * n, dtype=np.float32), np.empty(2 * n, dtype=np.float32)
    fcurve.keyframe_points.foreach_get("handle_left", left)
    fcurve.keyframe_points.foreach_get("handle_right", right)
    return left.reshape(n, 2), right.reshape(n, 2)


@dataclass
class _Channel:
    """One bone property's F-curves, by array index, with their keys read once."""

    curves: dict[int, object] = field(default_factory=dict)
    keys: dict[int, npt.NDArray[np.float32]] = field(default_factory=dict)  # (keys, 2) frame, value


def _bone_channels(
    fcurves, bone_names: tuple[str, ...], read_keys: bool = True
) -> tuple[dict[tuple[str, str], _Channel], list[str]]:
    """The pose-bone F-curves by (bone, property), with their keys read once unless ``read_keys`` is
    off; and the paths of F-curves that move the object itself."""
    channels: dict[tuple[str, str], _Channel] = {}
    other: list = []
    names = set(bone_names)
    for fc in fcurves or ():
        match = _BONE_PATH.match(fc.data_path)
        if match and _unescape(match.group(1)) in names:
            channel = channels.setdefault((_unescape(match.group(1)), match.group(2)), _Channel())
            channel.curves[fc.array_index] = fc
            if read_keys:
                channel.keys[fc.array_index] = curve_keys(fc)
        elif fc.data_path in _OBJECT_TRANSFORMS:
            other.append(fc)
    return channels, other


@dataclass(frozen=True, order=True)
class Reason:
    """Why the evaluated path was taken: ``code`` for code to test, ``text`` for people."""

    code: str  # object, nla, blended, drivers, constraints, inheritance, scale, muted, sparse, asked
    text: str


def _moves_the_object(obj, fc) -> bool:
    """An object-transform curve that changes the object (an FBX import keys the object where it
    stands, which changes nothing; the fast path reads the object's matrix once)."""
    if fc.mute or not len(fc.keyframe_points):
        return False
    left, right = curve_handles(fc)
    values = np.concatenate([curve_keys(fc)[:, 1], left[:, 1], right[:, 1]]).astype(np.float64)
    now = float(getattr(obj, fc.data_path)[fc.array_index])
    return bool(len(fc.modifiers) or not np.all(np.abs(values - now) <= 1e-6 * max(1.0, abs(now))))


def _between_keys(fc, keys: npt.NDArray, frames: npt.NDArray):
    """A curve whose keys are not on every frame: its handles and interpolations, for
    ``core.fcurves.evaluate_curve``; None where only stepping the scene gives Blender's values."""
    left, right = curve_handles(fc)
    interpolation = np.empty(len(keys), dtype=np.int32)
    fc.keyframe_points.foreach_get("interpolation", interpolation)
    if not evaluable(keys, left, right, interpolation, frames, fc.extrapolation):
        return None
    return left, right, interpolation


#: Constraints that move bones other than their owner and its children: the chain above it.
_CHAIN_CONSTRAINTS = ("IK", "SPLINE_IK")


def _evaluated_path_reasons(
    obj, rig: Rig, channels, object_curves, frames: npt.NDArray, names: tuple[str, ...] | None = None
) -> tuple[list[Reason], dict]:
    """Why the fast path would not give Blender's pose of the bones ``names`` (None: every bone;
    empty: it does), and the curves with keys between which it evaluates them: (bone, property,
    index) -> (left, right, interpolation)."""
    names = rig.bone_names if names is None else names
    reasons, between = [], {}
    anim = obj.animation_data
    if any(_moves_the_object(obj, fc) for fc in object_curves):
        reasons.append(Reason("object", "the action animates the object's own transform"))
    for track in anim.nla_tracks:
        if not track.mute and len(track.strips):
            reasons.append(Reason("nla", "NLA strips"))
            break
    if anim.action_influence < 1.0 or anim.action_blend_type != "REPLACE":
        reasons.append(Reason("blended", "the action is blended"))
    drivers = list(anim.drivers) + list(obj.data.animation_data.drivers if obj.data.animation_data else [])
    for driver in drivers:
        match = _BONE_PATH.match(driver.data_path)
        if match and _unescape(match.group(1)) not in names:
            continue  # a bone that places no model joint
        if (match or driver.data_path in _OBJECT_TRANSFORMS) and not driver.mute:
            reasons.append(Reason("drivers", f"drivers on {_unescape(match.group(1)) if match else 'the object'}"))
    for name in names:
        pbone = obj.pose.bones[name]
        bone = pbone.bone
        if any(c.enabled and c.influence > 0 for c in pbone.constraints):
            reasons.append(Reason("constraints", f"constraints on {name}"))
        if not bone.use_inherit_rotation or bone.inherit_scale != "FULL" or not bone.use_local_location:
            reasons.append(Reason("inheritance", f"non-default inheritance on {name}"))
        if np.abs(np.array(pbone.scale) - 1.0).max() > 1e-6 and (name, "scale") not in channels:
            reasons.append(Reason("scale", f"scale on {name}"))
    read = set(names)
    for name in (n for n in rig.bone_names if n not in read):  # an IK chain moves the bones above its owner
        if any(
            c.type in _CHAIN_CONSTRAINTS and c.enabled and c.influence > 0 for c in obj.pose.bones[name].constraints
        ):
            reasons.append(Reason("constraints", f"an IK constraint on {name}, which moves the bones above it"))
    first, last = frames[0], frames[-1]
    for (name, prop), channel in channels.items():
        if prop == "scale":
            values = np.concatenate([keys[:, 1] for keys in channel.keys.values()])
            if values.size and np.abs(values - 1.0).max() > 1e-6:
                reasons.append(Reason("scale", f"scale keys on {name}"))
            continue
        for index, fc in channel.curves.items():
            if fc.mute or len(fc.modifiers):
                reasons.append(Reason("muted", f"muted curves or modifiers on {name}"))
                break
            keys = channel.keys[index][:, 0]
            inside = keys[(keys >= first - _tolerance(first)) & (keys <= last + _tolerance(last))]
            if len(inside) != len(frames) or np.any(np.abs(inside - frames) > _tolerance(frames)):
                curve = _between_keys(fc, channel.keys[index], frames)
                if curve is None:
                    reasons.append(
                        Reason(
                            "sparse",
                            f"keys not on every frame for {name}, with an easing "
                            "interpolation, linear extrapolation or handles turned back",
                        )
                    )
                    break
                between[(name, prop, index)] = curve
    return sorted(set(reasons)), between


def _static_value(pbone, prop: str) -> npt.NDArray[np.float64]:
    return np.array(getattr(pbone, prop), dtype=np.float64)


def _fill_nan_rows(values: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray[np.bool_]]:
    """(frames, k) with NaN rows filled linearly in time from their neighbours; and which rows were."""
    if np.isfinite(values.sum()):  # the usual case, at the cost of one sum: nothing to fill
        return values, np.zeros(len(values), dtype=bool)
    bad = ~np.all(np.isfinite(values), axis=-1)
    if not bad.any():
        return values, bad
    if bad.all():
        raise ReadError("a channel has no finite key in this range")
    frames = np.arange(len(values))
    out = values.copy()
    for axis in range(values.shape[1]):
        known = np.isfinite(values[:, axis])
        out[:, axis] = np.interp(frames, frames[known], values[known, axis])
    return out, bad


def _tolerance(frame) -> npt.NDArray | float:
    """How far a stored key time may sit from where it was meant (float32 keys: about 1e-7 of the frame)."""
    return 1e-3 + 2.5e-7 * np.abs(frame)


def _on_every_frame(times: npt.NDArray, frames: npt.NDArray) -> bool:
    """One key on each of the take's frames and no other (dense mocap, the common case: checked first)."""
    if not len(times) == len(frames) >= 2:
        return False
    off = np.abs(times - frames)
    if off.max() <= _tolerance(np.abs(frames).min()):  # within the smallest frame's tolerance: all are
        return True
    return bool(np.all(off <= _tolerance(frames)))


def _is_dense(channel: _Channel, frames: npt.NDArray, step: float) -> bool:
    """Keys on the take's frames (whole frames, or every ``step`` frames), at most few of them missing."""
    first, last = frames[0], frames[-1]
    for keys in channel.keys.values():
        if _on_every_frame(keys[:, 0], frames):
            continue
        inside = keys[(keys[:, 0] >= first - _tolerance(first)) & (keys[:, 0] <= last + _tolerance(last)), 0]
        at = (inside - first) / step
        if len(inside) < 2 or np.any(np.abs(at - np.round(at)) * step > _tolerance(inside)):  # dense mocap sits on them
            return False
        if np.mean(np.abs(np.diff(np.round(at)) - 1.0) < 1e-6) < DENSE_SHARE:
            return False
    return True


def take_frames(channels: dict, first: int, last: int) -> tuple[npt.NDArray[np.float64], float]:
    """The take's frames inside ``first..last`` (scene frames) and the scene frames between them.

    Whole frames (step 1) unless the keys lie between frames: an import that scaled the take's time
    to the scene's rate keys every 0.8 frames (a 30 fps take in a 24 fps scene), and the take is then
    cleaned on its own keys, at its own rate. Keys between frames on no common spacing are refused:
    cleaning them frame by frame would resample the motion and lose the keys' timing."""
    grid = None
    for (name, _prop), channel in channels.items():
        for keys in channel.keys.values():
            inside = keys[(keys[:, 0] >= first - 1e-6) & (keys[:, 0] <= last + 1e-6), 0].astype(np.float64)
            off = np.abs(inside - np.round(inside)) > _tolerance(inside)
            if not off.any():
                continue
            steps = np.diff(inside)
            step = float(np.median(steps)) if len(steps) else 0.0
            at = (inside - inside[0]) / step if step > 0 else inside
            regular = step > 0 and not np.any(np.abs(at - np.round(at)) * step > _tolerance(inside))
            if regular and grid is not None:  # every channel on the same spacing and phase
                phase = (inside[0] - grid[0]) / step
                regular = abs(grid[1] - step) <= 1e-4 * step and abs(phase - round(phase)) * step <= _tolerance(
                    inside[0]
                )
            if not regular:
                raise ReadError(
                    f"{int(off.sum())} keys of {name!r} lie between frames (the first at frame "
                    f"{float(inside[off][0]):.3f}) on no common spacing: key the take on whole frames, "
                    "or set the scene's frame rate to the take's and import it without time scaling"
                )
            grid = grid or (float(inside[0]), step)
    if grid is None:
        return np.arange(first, last + 1, dtype=np.float64), 1.0
    start, step = grid
    start -= np.floor((start - first) / step + 1e-6) * step  # the earliest grid point in the range
    n = int(np.floor((last - start) / step + 1e-6)) + 1
    return start + step * np.arange(n), step


def _keyed_frames(channel: _Channel | None, frames: npt.NDArray, step: float = 1.0) -> npt.NDArray[np.bool_]:
    """(frames,) False where a curve of the channel skips a frame between its first and last key (a
    gap); frames before the first or after the last key are not gaps (the take starts or ends there)."""
    keyed = np.ones(len(frames), dtype=bool)
    if channel is None:
        return keyed
    for keys in channel.keys.values():
        keyed &= _has_key(keys[:, 0], frames, step)
    return keyed


def _has_key(times: npt.NDArray, frames: npt.NDArray, step: float) -> npt.NDArray[np.bool_]:
    """(frames,) True where a key sits on the frame, or the frame lies outside the keys' span."""
    if _on_every_frame(times, frames):
        return np.ones(len(frames), dtype=bool)
    has = (frames < times[0] - _tolerance(times[0])) | (frames > times[-1] + _tolerance(times[-1]))
    at = np.round((times - frames[0]) / step).astype(np.int64)
    on = (at >= 0) & (at < len(frames))
    on[on] &= np.abs(frames[at[on]] - times[on]) <= _tolerance(times[on])
    has[at[on]] = True
    return has


def read_take(
    obj: bpy.types.Object,
    first: int,
    last: int,
    force_evaluated: bool = False,
    threads: int = 1,
    bones: npt.NDArray[np.bool_] | None = None,  # (bones,) those whose pose matters (None: all)
) -> ArmatureTake:
    """Read ``obj``'s pose over frames ``first..last``: the fast path when it is exact, else the scene
    evaluated frame by frame. Bones left out of ``bones`` (those that place no model joint: fingers,
    face) are neither read nor checked: on the fast path they hold their current pose."""
    problem = armature_action_problem(obj)
    if problem:
        raise ReadError(problem)
    rig = armature_rig(obj)
    fcurves = action_fcurves(obj)
    names = rig.bone_names if bones is None else tuple(n for n, b in zip(rig.bone_names, bones, strict=True) if b)
    channels, object_curves = _bone_channels(fcurves, names)
    frames, step = take_frames(channels, first, last)
    n_frames, n_bones = len(frames), len(rig.bone_names)
    reasons, between = _evaluated_path_reasons(obj, rig, channels, object_curves, frames, names)
    if force_evaluated:
        reasons.append(Reason("asked", "asked for"))

    # Which channels have keys where: the frames a dense curve skips are missing joints.
    keyed = {"location": np.ones((n_frames, n_bones), bool), "rotation": np.ones((n_frames, n_bones), bool)}
    dense_channels = set()
    for k, name in enumerate(rig.bone_names):
        for kind, prop in (("location", "location"), ("rotation", rotation_property(rig.rotation_modes[k]))):
            channel = channels.get((name, prop))
            if channel is not None and _is_dense(channel, frames, step):
                dense_channels.add((name, prop))
                keyed[kind][:, k] = _keyed_frames(channel, frames, step)

    root_matrix = np.array(obj.matrix_world, dtype=np.float64)
    if not reasons:
        rotations, translations, values, nan_rot, nan_loc = _read_fast(obj, rig, channels, frames, threads, between)
        path = "fast"
    else:
        rotations, translations, values, nan_rot = _read_evaluated(obj, rig, frames)
        nan_loc = nan_rot
        path = "evaluated"
    return ArmatureTake(
        rig,
        frames,
        rotations,
        translations,
        values,
        root_matrix,
        path,
        dense_channels,
        ~keyed["rotation"] | nan_rot,
        ~keyed["location"] | nan_loc,
        reasons,
        step,
        # Kept for the write plan, which then need not read them again; long takes let them go
        # (they would be held through the whole cleanup).
        {(name, prop, index): keys for (name, prop), ch in channels.items() for index, keys in ch.keys.items()}
        if n_frames <= POSE_CACHE_FRAMES
        else {},
    )


def _read_fast(obj, rig: Rig, channels, frames, threads: int = 1, between: dict | None = None):
    """The pose from the keys: a curve keyed on every frame read as it is, the others
    (``between``) evaluated as Blender does."""
    between = between or {}
    n_frames, n_bones = len(frames), len(rig.bone_names)
    rotations = np.empty((n_frames, n_bones, 3, 3), dtype=ROTATION_DTYPE)
    locations, values_per_bone = [], []  # per bone, stacked once at the end
    nan_rows = {"location": [], "rotation": []}
    first = frames[0]
    for k, name in enumerate(rig.bone_names):
        pbone = obj.pose.bones[name]
        mode = rig.rotation_modes[k]
        for prop in ("location", rotation_property(mode)):
            static = _static_value(pbone, prop)
            values = np.empty((n_frames, len(static)))
            channel = channels.get((name, prop))
            unkeyed = [i for i in range(len(static)) if channel is None or i not in channel.keys]
            values[:, unkeyed] = static[unkeyed]  # the pose's own value where no curve keys it
            if channel is not None:
                for index, keys in channel.keys.items():
                    curve = between.get((name, prop, index))
                    if curve is not None:
                        values[:, index] = evaluate_curve(keys, *curve, frames)
                        continue
                    start = int(np.searchsorted(keys[:, 0], first - _tolerance(first)))
                    values[:, index] = keys[start : start + n_frames, 1]
            values, bad = _fill_nan_rows(values)
            nan_rows["location" if prop == "location" else "rotation"].append(bad)
            if prop == "location":
                locations.append(np.zeros_like(values) if rig.connected[k] else values)
            else:
                values_per_bone.append(values.astype(ROTATION_DTYPE))
    translations = np.stack(locations, axis=1, dtype=ROTATION_DTYPE)
    for mode in set(rig.rotation_modes):  # one conversion per rotation mode, all its bones at once
        bones = [k for k, m in enumerate(rig.rotation_modes) if m == mode]
        stacked = np.stack([values_per_bone[k] for k in bones], axis=1)  # (frames, bones, 3 or 4)

        def convert(block: slice, bones=bones, stacked=stacked, mode=mode) -> None:
            rotations[block, bones] = mode_to_rotations(stacked[block], mode)

        map_blocks(convert, frame_blocks(n_frames, threads), threads)  # in blocks: small temporaries
    nan_rotation, nan_location = (np.stack(nan_rows[kind], axis=1) for kind in ("rotation", "location"))
    return rotations, translations, values_per_bone, nan_rotation, nan_location


def _read_evaluated(obj, rig: Rig, frames):
    """The scene evaluated per frame: armature-space bone matrices -> local transforms."""
    scene = bpy.context.scene
    keep_frame = scene.frame_current, scene.frame_subframe
    n_frames, n_bones = len(frames), len(rig.bone_names)
    pose_bones = obj.pose.bones
    matrices = np.empty((n_frames, len(pose_bones) * 16), dtype=np.float32)
    props = {mode: rotation_property(mode) for mode in set(rig.rotation_modes)}
    raw = {
        prop: np.empty((n_frames, len(pose_bones) * (3 if prop == "rotation_euler" else 4)), dtype=np.float32)
        for prop in set(props.values())
    }
    try:
        for i, frame in enumerate(frames):  # the general path: Blender evaluates each frame
            scene.frame_set(int(np.floor(frame)), subframe=float(frame - np.floor(frame)))
            pose_bones.foreach_get("matrix", matrices[i])
            for prop, buffer in raw.items():
                pose_bones.foreach_get(prop, buffer[i])
    finally:
        scene.frame_set(keep_frame[0], subframe=keep_frame[1])
    pose = matrices.reshape(n_frames, -1, 4, 4).transpose(0, 1, 3, 2)[:, rig.order].astype(np.float64)
    skel = rig.skeleton
    rest_local = np.tile(np.eye(4), (n_bones, 1, 1))
    rest_local[:, :3, :3] = skel.rest_rotations
    rest_local[:, :3, 3] = skel.offsets
    local = np.empty_like(pose)
    for k, p in enumerate(skel.parents):
        parent = np.eye(4) if p < 0 else pose[:, p]
        local[:, k] = np.linalg.inv(rest_local[k]) @ np.linalg.inv(parent) @ pose[:, k]
    nan_rows = ~np.all(np.isfinite(local.reshape(n_frames, n_bones, -1)), axis=-1)
    for k in range(n_bones):  # hold the last good frame where Blender gave NaN
        if nan_rows[:, k].any():
            good = np.flatnonzero(~nan_rows[:, k])
            if not len(good):
                raise ReadError(f"bone {rig.bone_names[k]!r} has no finite pose in this range")
            nearest = good[np.clip(np.searchsorted(good, np.arange(n_frames)), 0, len(good) - 1)]
            local[:, k] = local[nearest, k]
    u, _, vt = np.linalg.svd(local[..., :3, :3])
    rotations = (u @ vt).astype(ROTATION_DTYPE)  # scale, if any, is dropped: the model moves joints only
    translations = local[..., :3, 3].astype(ROTATION_DTYPE)
    values_per_bone = []
    for k, mode in enumerate(rig.rotation_modes):
        width = 3 if props[mode] == "rotation_euler" else 4
        b = rig.order[k]
        values = raw[props[mode]][:, b * width : (b + 1) * width].astype(np.float64)
        values = _fill_nan_rows(values)[0] if np.isfinite(values).any() else values
        values_per_bone.append(values.astype(ROTATION_DTYPE))
    return rotations, translations, values_per_bone, nan_rows


def evaluated_joint_heads_tails(obj: bpy.types.Object, frames) -> tuple[npt.NDArray, npt.NDArray]:
    """World heads and tails (frames, pose bones, 3) as Blender evaluates them: the reference."""
    scene = bpy.context.scene
    keep = scene.frame_current
    world = np.array(obj.matrix_world)
    n_bones = len(obj.pose.bones)
    heads = np.empty((len(frames), n_bones * 3), dtype=np.float32)
    tails = np.empty_like(heads)
    try:
        for i, frame in enumerate(frames):  # the reference: Blender evaluates each frame
            scene.frame_set(int(np.floor(frame)), subframe=float(frame - np.floor(frame)))
            obj.pose.bones.foreach_get("head", heads[i])
            obj.pose.bones.foreach_get("tail", tails[i])
    finally:
        scene.frame_set(keep)
    heads = heads.reshape(len(frames), n_bones, 3).astype(np.float64)
    tails = tails.reshape(len(frames), n_bones, 3).astype(np.float64)
    return heads @ world[:3, :3].T + world[:3, 3], tails @ world[:3, :3].T + world[:3, 3]


def evaluated_model_joints(obj: bpy.types.Object, frames, joint_map: JointMap) -> npt.NDArray[np.float64]:
    """(frames, 22, 3) the model joints as Blender evaluates them, world (Blender axes); NaN if unmapped."""
    heads, tails = evaluated_joint_heads_tails(obj, frames)
    return joint_map.resolve([b.name for b in obj.pose.bones]).gather(heads, tails)


# --- writing -------------------------------------------------------------------------------------


@dataclass
class _CurveWrite:
    data_path: str
    index: int
    group: str
    curve: object | None  # None: a new curve
    co: npt.NDArray[np.float32]  # (keys, 2)
    interpolation: npt.NDArray[np.int32] | None  # (keys,) enum values, None keeps what is there
    handles: tuple[npt.NDArray, npt.NDArray] | None  # left and right (keys, 2), None lets Blender place them
    rebuild: bool  # the key count changes: clear and add
    handle_types: npt.NDArray[np.int32] | None = None  # (2, keys) left and right types to restore after a rebuild


def _plan_reduced(fc, data_path, index, group, frames, values, keys, kinds, inside, keep) -> _CurveWrite:
    """Reduce Keys: Bezier keys on the kept frames with the handles ``core.keys`` played them with
    (aligned, so that editing keeps them smooth); the keys outside the range (``~inside``) as they
    were. ``fc`` None (a new curve): ``keys``, ``kinds`` and ``inside`` are None."""
    step = float(frames[1] - frames[0]) if len(frames) > 1 else 1.0
    times = frames[keep].astype(np.float64)
    left, right = key_handles(times, values[keep], slopes_of(values)[keep] / step)
    if fc is not None and len(keys):
        interp = np.empty(len(keys), dtype=np.int32)
        fc.keyframe_points.foreach_get("interpolation", interp)
        old_left, old_right = curve_handles(fc)
        outside = ~inside
        left = np.concatenate([old_left[outside], left])
        right = np.concatenate([old_right[outside], right])
        interp = np.concatenate([interp[outside], np.full(len(times), _INTERPOLATION["BEZIER"], dtype=np.int32)])
        kinds = np.concatenate([kinds[:, outside], np.full((2, len(times)), _HANDLE_ALIGNED, dtype=np.int32)], axis=1)
        co = np.concatenate([keys[outside].astype(np.float64), np.stack([times, values[keep]], axis=-1)])
    else:
        interp = np.full(len(times), _INTERPOLATION["BEZIER"], dtype=np.int32)
        kinds = np.full((2, len(times)), _HANDLE_ALIGNED, dtype=np.int32)
        co = np.stack([times, values[keep]], axis=-1)
    order = np.argsort(co[:, 0], kind="stable")
    return _CurveWrite(
        data_path, index, group, fc, co[order].astype(np.float32), interp[order],
        (left[order].astype(np.float32), right[order].astype(np.float32)), True, kinds[:, order],
    )  # fmt: skip


def _plan_curve(fc, data_path, index, group, frames, values, dense, keys=None, keep=None) -> _CurveWrite:
    """New keys for one curve: ``values`` (frames,) at ``frames``; ``keys``, the curve's keys if
    already read; ``keep`` (frames,), with Reduce Keys: the frames keyed in the range."""
    if fc is None and keep is not None:
        return _plan_reduced(None, data_path, index, group, frames, values, None, None, None, keep)
    if fc is None:
        co = np.stack([frames.astype(np.float64), values], axis=-1)
        return _CurveWrite(data_path, index, group, None, co.astype(np.float32), None, None, True)
    if keys is None or len(keys) != len(fc.keyframe_points):
        keys = curve_keys(fc)
    n = len(keys)
    kinds = np.empty(2 * n, dtype=np.int32)
    fc.keyframe_points.foreach_get("handle_left_type", kinds[:n])
    fc.keyframe_points.foreach_get("handle_right_type", kinds[n:])
    first, last = frames[0], frames[-1]
    inside = (keys[:, 0] >= first - _tolerance(first)) & (keys[:, 0] <= last + _tolerance(last))
    if keep is not None:  # the range's keys replaced by the kept frames; keys outside it stay as they were
        return _plan_reduced(fc, data_path, index, group, frames, values, keys, kinds.reshape(2, n), inside, keep)
    new_y = keys[:, 1].copy()
    times = keys[inside, 0]
    if len(times) == len(frames) and np.array_equal(times, frames):  # a key on every frame (interp: the same numbers)
        new_y[inside] = values
    else:
        new_y[inside] = np.interp(times, frames, values)
    handles = None
    # free or aligned handles move with their key; Blender places the rest
    if ((kinds == _HAND_PLACED[0]) | (kinds == _HAND_PLACED[1])).any():
        left, right = curve_handles(fc)
        delta = (new_y - keys[:, 1]).astype(np.float32)
        left[:, 1] += delta
        right[:, 1] += delta
        handles = (left, right)
    co = keys.copy()
    co[:, 1] = new_y
    if dense:
        step = float(frames[1] - frames[0]) if len(frames) > 1 else 1.0
        have = _has_key(keys[:, 0], frames, step) if n else np.ones(len(frames), bool)
        if not have.all():  # a gap the model filled: key it, with the curve's usual interpolation
            interp = np.empty(n, dtype=np.int32)
            fc.keyframe_points.foreach_get("interpolation", interp)
            added = frames[~have]
            usual = int(np.bincount(interp[inside] if inside.any() else interp, minlength=3).argmax()) if n else 1
            add_co = np.stack([added.astype(np.float64), values[~have]], axis=-1)
            co = np.concatenate([co, add_co])
            interp = np.concatenate([interp, np.full(len(added), usual, dtype=np.int32)])
            kinds = np.concatenate([kinds.reshape(2, n), np.full((2, len(added)), 4, dtype=np.int32)], axis=1)
            order = np.argsort(co[:, 0], kind="stable")
            return _CurveWrite(
                data_path, index, group, fc, co[order].astype(np.float32), interp[order], None, True, kinds[:, order]
            )
    return _CurveWrite(data_path, index, group, fc, co.astype(np.float32), None, handles, False)


def rotations_in_modes(
    take: ArmatureTake,
    rotations: npt.NDArray,  # (frames, bones, 3, 3) new local rotations
    bones: list[int],  # skeleton indices of the bones to write
    threads: int = 1,  # threads for the conversion (0: every core)
) -> dict[int, npt.NDArray[np.float64]]:
    """bone -> (frames, 3 or 4) its new rotations in its rotation mode, continuous with the take's."""
    in_mode = {}
    for mode in {take.rig.rotation_modes[k] for k in bones}:  # one conversion per rotation mode
        group = [k for k in bones if take.rig.rotation_modes[k] == mode]
        reference = np.stack([take.rotation_values[k] for k in group], axis=1)
        converted = np.empty(reference.shape, dtype=np.float64)

        def convert(block: slice, group=group, mode=mode, reference=reference, converted=converted) -> None:
            converted[block] = rotations_to_mode(rotations[block][:, group], mode, reference[block])

        map_blocks(convert, frame_blocks(len(reference), threads), threads)  # in blocks: small temporaries
        in_mode.update({k: converted[:, i] for i, k in enumerate(group)})
    return in_mode


def plan_write(
    obj: bpy.types.Object,
    take: ArmatureTake,
    in_mode: dict[int, npt.NDArray],  # bone -> (frames, 3 or 4) new rotations in its mode (rotations_in_modes)
    translations: npt.NDArray,  # (frames, bones, 3) new local translations
    bones: list[int],  # skeleton indices of the bones to write
    write_location: list[int],  # of those, the bones whose location to write
    keep: npt.NDArray[np.bool_] | None = None,  # (frames,) Reduce Keys: key only these frames
) -> list[_CurveWrite]:
    """Every curve's new keys, computed before anything is written (raises on non-finite values)."""
    fcurves = action_fcurves(obj)
    channels, _ = _bone_channels(fcurves, take.rig.bone_names, read_keys=False)  # keys: take.curve_keys
    plans = []
    for k in bones:
        name = take.rig.bone_names[k]
        mode = take.rig.rotation_modes[k]
        props = [(rotation_property(mode), in_mode[k])]
        if k in write_location:
            props.append(("location", translations[:, k]))
        for prop, values in props:
            if not np.all(np.isfinite(values)):
                raise ReadError(f"the cleaned {prop} of {name!r} is not finite; nothing was written")
            channel = channels.get((name, prop))
            path = f'pose.bones["{bpy.utils.escape_identifier(name)}"].{prop}'
            for index in range(values.shape[1]):
                fc = channel.curves.get(index) if channel is not None else None
                dense = (name, prop) in take.dense_channels
                known = take.curve_keys.get((name, prop, index))  # read a moment ago, nothing written since
                plans.append(_plan_curve(fc, path, index, name, take.frames, values[:, index], dense, known, keep))
    return plans


def apply_write(obj: bpy.types.Object, plans: list[_CurveWrite]) -> None:
    """Set the planned keys with ``foreach_set``. New F-curves are all created first: if Blender
    refuses one, those created are removed again and nothing else has been touched."""
    action = obj.animation_data.action
    curves = [plan.curve for plan in plans]
    missing = [i for i, c in enumerate(curves) if c is None]
    if missing:
        fcurves = _ensure_fcurve_collection(obj, action)
        created = []
        try:
            for i in missing:
                created.append(_new_fcurve(fcurves, plans[i].data_path, plans[i].index, plans[i].group))
        except Exception:
            for fc in created:
                fcurves.remove(fc)
            raise
        for i, fc in zip(missing, created, strict=True):
            curves[i] = fc
    for plan, fc in zip(plans, curves, strict=True):
        points = fc.keyframe_points
        if plan.rebuild:
            points.clear()
            points.add(len(plan.co))
        points.foreach_set("co", plan.co.reshape(-1))
        if plan.interpolation is not None:
            points.foreach_set("interpolation", plan.interpolation)
        elif plan.curve is None:
            points.foreach_set("interpolation", np.full(len(plan.co), _INTERPOLATION["LINEAR"], dtype=np.int32))
        if plan.handle_types is not None:
            points.foreach_set("handle_left_type", plan.handle_types[0])
            points.foreach_set("handle_right_type", plan.handle_types[1])
        if plan.handles is not None:
            points.foreach_set("handle_left", plan.handles[0].astype(np.float32).reshape(-1))
            points.foreach_set("handle_right", plan.handles[1].astype(np.float32).reshape(-1))
        times = plan.co[:, 0]
        if not plan.rebuild and plan.handles is None and np.all(times[1:] - times[:-1] > _MERGED_KEYS_FRAMES):
            points.handles_recalc()  # Blender-placed handles, keys in order and apart: all update() would do
        else:
            fc.update()  # also sorts, merges keys closer than 0.01 frame and uncrosses hand-placed handles


class WriteError(RuntimeError):
    """Blender refused the write; nothing was changed."""


def check_writable(obj: bpy.types.Object) -> None:
    """Refuse (ReadError) an action linked from a library: it is read-only."""
    action = obj.animation_data.action if armature_action_problem(obj) is None else None
    if action is not None and action.library is not None:
        raise ReadError(
            f"action {action.name!r} is linked from {action.library.filepath!r} and read-only; make it local first"
        )


def other_action_users(obj: bpy.types.Object) -> int:
    """How many users besides ``obj`` (and a fake user) the action has: they all change with it."""
    action = obj.animation_data.action
    return max(0, action.users - 1 - int(action.use_fake_user))


def _keep_original(obj: bpy.types.Object) -> bpy.types.Action:
    """A copy of the action as it is now, kept with a fake user."""
    action = obj.animation_data.action
    copy = action.copy()
    copy.name = f"{action.name} (original)"
    copy.use_fake_user = True
    return copy


def write_keys(obj: bpy.types.Object, plans: list[_CurveWrite], keep_original: bool = True) -> None:
    """Write the planned keys at once. With ``keep_original``, the action as it was is kept first
    (the first original of this action: a second cleanup keeps the one before the first) and
    remembered on the object. If Blender refuses, WriteError, and nothing is changed."""
    action = obj.animation_data.action
    fresh_copy = None
    if keep_original and (obj.eld_original_action is None or obj.eld_cleaned_action != action):
        fresh_copy = _keep_original(obj)
    try:
        apply_write(obj, plans)
    except Exception as exc:  # Blender refused a new F-curve: nothing was written
        if fresh_copy is not None:
            bpy.data.actions.remove(fresh_copy)
        raise WriteError(f"writing the keys failed, nothing was changed: {exc}") from exc
    if fresh_copy is not None:
        obj.eld_original_action, obj.eld_cleaned_action = fresh_copy, action


def original_action_name(obj: bpy.types.Object) -> str:
    return obj.eld_original_action.name if obj.eld_original_action else ""


def store_summary(obj: bpy.types.Object, text: str) -> None:
    obj.eld_last_summary = text


def last_summary(obj: bpy.types.Object | None) -> dict | None:
    """The last denoise's summary stored on ``obj``, or None."""
    if obj is None or not getattr(obj, "eld_last_summary", ""):
        return None
    try:
        return json.loads(obj.eld_last_summary)
    except ValueError:
        return None


# --- the scene, the selection and the armature's own settings ------------------------------------


def armature_problem(obj: bpy.types.Object | None) -> str | None:
    """Why ``obj`` is no armature, in the words a poll shows, or None."""
    return "Select an armature" if obj is None or obj.type != "ARMATURE" else None


def armature_action_problem(obj: bpy.types.Object | None) -> str | None:
    """Why ``obj`` cannot be denoised, in the words a poll shows, or None: polls, the worker and the
    panels all ask this one question."""
    if armature_problem(obj):
        return "Select an armature with an action"
    if obj.animation_data is None or obj.animation_data.action is None:
        return f"Armature {obj.name!r} has no action"
    return None


def bone_names(obj: bpy.types.Object) -> list[str]:
    return [b.name for b in obj.data.bones]


def bone_parents(obj: bpy.types.Object) -> dict[str, str | None]:
    """Each bone's parent's name (None for a root)."""
    return {b.name: b.parent.name if b.parent else None for b in obj.data.bones}


def has_bone(obj: bpy.types.Object, name: str) -> bool:
    return name in obj.pose.bones


def action_name(obj: bpy.types.Object) -> str:
    return obj.animation_data.action.name


def action_frames(obj: bpy.types.Object) -> tuple[int, int]:
    """The action's keyed frame range (first, last)."""
    start, end = obj.animation_data.action.frame_range
    return int(start), int(end)


def scene_fps(scene: bpy.types.Scene | None = None) -> float:
    render = (scene or bpy.context.scene).render
    return render.fps / render.fps_base


def custom_joint_map(obj: bpy.types.Object) -> dict[str, BonePoint]:
    """The custom joint map stored on the armature: model joint -> bone point ({} if none)."""
    return {i.joint: BonePoint(i.bone, "tail" if i.use_tail else "head") for i in obj.data.eld_joint_map if i.bone}


def store_custom_joint_map(obj: bpy.types.Object, joint_map: JointMap, scene=None) -> None:
    """Store ``joint_map`` on the armature as its custom map, one row per model joint, and make it
    the scene's choice."""
    items = obj.data.eld_joint_map
    items.clear()
    for joint in MODEL_JOINTS:
        item = items.add()
        item.joint = joint
        point = joint_map.points.get(joint)
        item.bone = point.bone if point else ""
        item.use_tail = bool(point and point.end == "tail")
    (scene or bpy.context.scene).eld_settings.joint_map = "CUSTOM"


def visible_fcurves(obj, space=None) -> list:
    """The cleaned action's F-curves the Graph Editor shows: not hidden, and for selected bones when
    it shows only selected ones."""
    curves = [fc for fc in action_fcurves(obj) or [] if not fc.hide]
    dopesheet = getattr(space, "dopesheet", None)
    if dopesheet is not None and dopesheet.show_only_selected:
        chosen = selected_bone_names(obj)
        curves = [
            fc for fc in curves if not fc.data_path.startswith("pose.bones") or fc.data_path.split('"')[1] in chosen
        ]
    return curves


def curve_identity(fc) -> tuple[str, int, int]:
    """(data path, index, key count): what a cache of a curve's keys is keyed by."""
    return fc.data_path, fc.array_index, len(fc.keyframe_points)


def matching_curves(curves, others) -> list[tuple]:
    """(curve, the curve of ``others`` on the same channel) for each curve that has one."""
    by_path = {(fc.data_path, fc.array_index): fc for fc in others}
    pairs = [(fc, by_path.get((fc.data_path, fc.array_index))) for fc in curves]
    return [(fc, other) for fc, other in pairs if other is not None]


def display_scale(fc, scene) -> float:
    """The Graph Editor shows rotations in degrees when the scene's rotation unit is degrees."""
    rotation = "rotation_euler" in fc.data_path or fc.data_path.endswith("rotation_axis_angle")
    degrees = scene.unit_settings.system_rotation == "DEGREES"
    if fc.data_path.endswith("rotation_axis_angle") and fc.array_index != 0:
        rotation = False  # the axis is not an angle
    return 180.0 / np.pi if rotation and degrees else 1.0


# --- the kept original ---------------------------------------------------------------------------


def kept_original(obj: bpy.types.Object | None) -> bpy.types.Action | None:
    """The kept original of the object's current action, or None (none kept, or it belongs to
    another action the object played when it was denoised)."""
    if armature_action_problem(obj) is not None:
        return None
    original = getattr(obj, "eld_original_action", None)
    if original is None or obj.eld_cleaned_action != obj.animation_data.action:
        return None
    return original


def revert_to_original(obj: bpy.types.Object) -> str:
    """The kept original becomes the action again, under the cleaned action's name; the cleaned one
    is deleted when nothing else uses it. Returns the action's name."""
    original = obj.eld_original_action
    cleaned = obj.animation_data.action
    name = cleaned.name
    assign_action(obj, original)
    original.use_fake_user = False
    obj.eld_original_action = obj.eld_cleaned_action = None
    obj.eld_last_summary = ""
    if cleaned.users == 0:
        bpy.data.actions.remove(cleaned)
    original.name = name
    return name


def accept_cleaned(obj: bpy.types.Object) -> None:
    """Keep the cleaned action; delete the kept original."""
    original = obj.eld_original_action
    obj.eld_original_action = obj.eld_cleaned_action = None
    original.use_fake_user = False
    if original.users == 0:
        bpy.data.actions.remove(original)


def select_bone_curves(obj: bpy.types.Object, name: str) -> None:
    """Select the bone ``name`` and only its F-curves and keys."""
    select_only_bone(obj, name)
    prefix = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
    for fc in action_fcurves(obj) or []:
        mine = fc.data_path.startswith(prefix)
        fc.select = mine
        fc.keyframe_points.foreach_set("select_control_point", [mine] * len(fc.keyframe_points))


# --- files, for the batch ------------------------------------------------------------------------


def open_blend(path) -> None:
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)


def open_empty() -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)


def import_fbx(path) -> None:
    result = bpy.ops.import_scene.fbx(filepath=str(path))
    if result != {"FINISHED"}:
        raise ReadError(f"Blender's FBX importer could not read the file ({result})")


def save_blend_copy(path) -> None:
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=False)


def export_fbx(path) -> None:
    """Blender's FBX exporter as users run it: every action baked over its own frames (from time zero,
    so that the importer puts the take back on the frames it came from), no leaf bones."""
    bpy.ops.export_scene.fbx(filepath=str(path), bake_anim=True, add_leaf_bones=False)


def export_fbx_first_frames(path, obj: bpy.types.Object, first: int) -> None:
    """:func:`export_fbx` with every key kept, of the frames ``first`` and ``first + 1`` of ``obj``'s
    action alone (its frame range set for the export and put back)."""
    action = obj.animation_data.action
    kept = (action.use_frame_range, action.frame_start, action.frame_end)
    try:
        action.use_frame_range = True
        action.frame_start, action.frame_end = first, first + 1
        result = bpy.ops.export_scene.fbx(
            filepath=str(path), bake_anim=True, add_leaf_bones=False, bake_anim_simplify_factor=0.0
        )
    finally:
        action.use_frame_range = kept[0]
        action.frame_start, action.frame_end = kept[1], kept[2]
    if result != {"FINISHED"}:
        raise WriteError(f"Blender's FBX exporter did not finish ({result})")


def only_animated_armature() -> tuple[bpy.types.Object, int, int, float]:
    """The scene's one animated object, an armature, and the frames its action bakes to FBX (first,
    count: a frame apart from the range's start, as the exporter steps; and the range's length);
    ReadError where the scene has more than one action or animated object, the armature object is
    constrained, or the range starts between frames."""
    armatures = animated_armatures()
    animated = [o for o in bpy.context.scene.objects if o.animation_data is not None and o.animation_data.action]
    if len(armatures) != 1 or len(animated) != 1 or len(bpy.data.actions) != 1:
        raise ReadError("not one armature with one action")
    if len(armatures[0].constraints):
        raise ReadError("the armature object has constraints")
    start, end = armatures[0].animation_data.action.frame_range
    first, count = round(start), len(np.arange(start, np.nextafter(end, np.inf)))
    if abs(start - first) > 1e-3 or count < 2:
        raise ReadError(f"the action's range {start:.4f}-{end:.4f} does not start on a frame")
    return armatures[0], first, count, float(end - start)


def animated_armatures() -> list[bpy.types.Object]:
    """The scene's animated armatures, one per action: an action shared by several is cleaned once."""
    seen, out = set(), []
    for obj in bpy.context.scene.objects:
        if armature_action_problem(obj) is None:
            key = (obj.animation_data.action.name, action_slot_identifier(obj))
            if key not in seen:
                seen.add(key)
                out.append(obj)
    return out


def make_active(obj: bpy.types.Object) -> None:
    bpy.context.view_layer.objects.active = obj
