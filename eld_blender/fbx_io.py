"""Writing a cleaned take as FBX without Blender's frame-by-frame bake.

Blender's exporter bakes an armature's animation by setting the scene to every frame and asking
each bone for its transform in Python: most of an FBX file's time in the batch. Here Blender writes
the file itself (every object, the bind pose, the animation stack and every bone's curves) with a
bake of two frames, and the curves' keys are then replaced by the whole take's, worked out in numpy
(``core.fbxcurves``), through Blender's own FBX reader and writer modules. The two frames Blender
baked check the numpy curves: a take they do not match, or a scene this does not cover (several
actions, an animated object, a take off the fast read path), is written by Blender's bake instead.
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from . import blender_io
from .core.fbxcurves import KTIME_PER_SECOND, bone_curves, held, key_times

#: How far the numpy curves may sit from the two frames Blender baked: float32 in the file
TOLERANCE_LOCATION = 1e-5  # of the take's largest bone location (its size; Blender's pose is float32)
TOLERANCE_DEGREES = 1e-2
_PROPS = {"Lcl Translation": 0, "Lcl Rotation": 1, "Lcl Scaling": 2}


class _NotCoveredError(Exception):
    """The scene is not one this path writes; the message says why (Blender's bake writes it)."""


def export_fbx(path) -> str:
    """Write the scene's animated armature to ``path`` as FBX; returns how: "numpy curves", or
    "Blender's bake (why)" where the numpy curves do not cover the scene."""
    try:
        _export_with_numpy_curves(path)
        return "numpy curves"
    except Exception as exc:  # noqa: BLE001 - a file this path cannot write is still written, by Blender
        blender_io.export_fbx(path)
        reason = str(exc) if isinstance(exc, _NotCoveredError) else f"the numpy curves failed: {exc!r}"
        return f"Blender's bake ({reason})"


def _export_with_numpy_curves(path) -> None:
    armature, take, length = _the_take()
    handle, baked = tempfile.mkstemp(suffix=".fbx", prefix="eld_two_frames_")
    os.close(handle)
    try:
        blender_io.export_fbx_first_frames(baked, armature, int(take.frames[0]))
        _write_with_curves(baked, path, take, length)
    finally:
        os.remove(baked)


def _the_take():
    try:
        obj, first, count, length = blender_io.only_animated_armature()
        take = blender_io.read_take(obj, first, first + count - 1)
    except blender_io.ReadError as exc:
        raise _NotCoveredError(str(exc)) from None
    if take.path != "fast" or take.frame_step != 1.0:
        raise _NotCoveredError("the take is read frame by frame: " + "; ".join(r.text for r in take.reasons))
    return obj, take, length


def _child(elem, name: bytes):
    return next((c for c in elem[3] if c[0] == name), None)


def _write_with_curves(source: str, target, take, length: float) -> None:
    from io_scene_fbx import encode_bin, parse_fbx  # Blender's own, beside its exporter

    root, version = parse_fbx.parse(source, use_namedtuple=False)
    objects, connections = _child(root, b"Objects"), _child(root, b"Connections")
    by_id = {e[1][0]: e for e in objects[3] if e[1]}
    stacks = [e for e in objects[3] if e[0] == b"AnimationStack"]
    if len(stacks) != 1:
        raise _NotCoveredError(f"{len(stacks)} animation stacks")
    node_of = {}  # curve node id -> (model name, is it a bone, property)
    for link in connections[3]:
        node, owner = by_id.get(link[1][1]), by_id.get(link[1][2])
        if node is None or node[0] != b"AnimationCurveNode" or owner is None or owner[0] == b"AnimationLayer":
            continue
        if owner[0] not in (b"Model", b"NodeAttribute"):  # a shape key's, which bones may drive
            raise _NotCoveredError(f"animation curves on a {owner[0].decode()}")
        name = owner[1][1].split(b"\x00")[0].decode()
        node_of[link[1][1]] = (name, owner[0] == b"Model" and owner[1][2] == b"LimbNode", link[1][3].decode())
    locations, angles = bone_curves(take.rig.skeleton, take.rotations, take.translations)
    bone = {name: k for k, name in enumerate(take.rig.bone_names)}
    size = max(float(np.abs(locations).max()), 1e-9)
    fps = blender_io.scene_fps()
    n = len(take.frames)
    times = key_times(n, fps)
    ends = times[[0, -1]]
    for link in connections[3]:
        curve = by_id.get(link[1][1])
        if curve is None or curve[0] != b"AnimationCurve" or link[1][2] not in node_of:
            continue
        model, limb, prop = node_of[link[1][2]]
        baked = np.asarray(_child(curve, b"KeyValueFloat")[1][0], dtype=np.float64)
        if len(baked) != 2 or (limb and prop not in _PROPS):
            raise _NotCoveredError(f"an unexpected curve: {model} {prop}")
        if limb and model in bone:
            axis = "XYZ".index(link[1][3].decode()[-1])
            k = bone[model]
            values = (locations[:, k, axis], angles[:, k, axis], np.ones(n))[_PROPS[prop]]
            _check(model, prop, baked, values[:2], size)
        elif held(baked):  # the armature's own transform, a still camera's lens: held
            values = np.full(n, baked[0])
        else:
            raise _NotCoveredError(f"{model} moves")
        few = held(values)
        _child(curve, b"KeyValueFloat")[1][0] = (values[[0, -1]] if few else values).astype(np.float32)
        _child(curve, b"KeyTime")[1][0] = ends if few else times
        _child(curve, b"KeyAttrRefCount")[1][0] = np.array([2 if few else n], dtype=np.int32)
    stop = int(length / fps * KTIME_PER_SECOND)  # as the exporter times an action's stack: from its start
    for prop in _child(stacks[0], b"Properties70")[3]:
        if prop[1][0] in (b"LocalStop", b"ReferenceStop"):
            prop[1][4] = stop
    for entry in _child(root, b"Takes")[3]:
        for time in entry[3] if entry[0] == b"Take" else ():
            if time[0] in (b"LocalTime", b"ReferenceTime"):
                time[1][:2] = [0, stop]
    encode_bin.write(str(target), _encodable(root, encode_bin), version)


def _check(model: str, prop: str, baked, ours, size: float) -> None:
    if prop == "Lcl Rotation":
        difference = np.abs((baked - ours + 180.0) % 360.0 - 180.0)  # a whole turn apart is the same
        limit = TOLERANCE_DEGREES
    else:
        difference = np.abs(baked - ours)
        limit = TOLERANCE_LOCATION * (1.0 if prop == "Lcl Scaling" else size)
    if difference.max() > limit:
        raise _NotCoveredError(f"{model}'s {prop} differs from Blender's by {difference.max():.2g}")


def _encodable(elem, encode_bin):
    """A parsed FBX element (id, props, types, children) as the writer's element."""
    out = encode_bin.FBXElem(elem[0])
    add = {
        b"Z": out.add_int8, b"Y": out.add_int16, b"B": out.add_bool, b"C": out.add_char, b"I": out.add_int32,
        b"F": out.add_float32, b"D": out.add_float64, b"L": out.add_int64, b"R": out.add_bytes,
        b"S": out.add_string, b"i": out.add_int32_array, b"l": out.add_int64_array, b"f": out.add_float32_array,
        b"d": out.add_float64_array, b"b": out.add_bool_array, b"c": out.add_byte_array,
    }  # fmt: skip
    for value, kind in zip(elem[1], elem[2], strict=True):
        add[bytes([kind])](value)
    out.elems = [_encodable(child, encode_bin) for child in elem[3]]
    return out
