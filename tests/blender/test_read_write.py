"""Reading an armature's take (fast and evaluated paths) and writing keys back, on real takes."""

import json

import bpy
import numpy as np
import pytest

from .takes import addon, import_bvh, keys_snapshot, same_keys


def _world_heads_tails(take):
    from eld_blender.core.skeleton import forward_kinematics, tail_positions

    heads, world_rot = forward_kinematics(take.rig.skeleton, take.rotations, take.translations, take.root_matrix)
    return heads, tail_positions(take.rig.skeleton, heads, world_rot)


def _against_blender(obj, take, sample):
    io = addon("blender_io")
    heads, tails = io.evaluated_joint_heads_tails(obj, take.frames[sample])
    order = take.rig.order
    ours_h, ours_t = _world_heads_tails(take)
    return max(np.abs(ours_h[sample] - heads[:, order]).max(), np.abs(ours_t[sample] - tails[:, order]).max())


@pytest.mark.parametrize("take_name", ["02_01.bvh", "05_06.bvh.gz"])
def test_fast_and_evaluated_reads_match_blenders_pose_on_a_scaled_rotated_armature(
    blender, cmu_dir, tmp_path, take_name
):
    obj = import_bvh(cmu_dir / take_name, tmp_path)
    obj.scale = (0.01, 0.01, 0.01)  # a rig in metres, turned and moved
    obj.rotation_euler = (0.3, -0.2, 1.1)
    obj.location = (2.0, -1.0, 0.5)
    bpy.context.view_layer.update()
    io = addon("blender_io")
    first, last = io.frame_range(obj, "ACTION")
    fast = io.read_take(obj, first, last)
    assert fast.path == "fast" and fast.reasons == [] and len(fast.dense_channels) == 44
    sample = np.linspace(0, len(fast.frames) - 1, 15).astype(int)
    assert _against_blender(obj, fast, sample) < 1e-4  # Blender units (here metres)
    evaluated = io.read_take(obj, first, last, force_evaluated=True)
    assert evaluated.path == "evaluated"
    assert _against_blender(obj, evaluated, sample) < 1e-4
    heads_fast, _ = _world_heads_tails(fast)
    heads_eval, _ = _world_heads_tails(evaluated)
    assert np.abs(heads_fast - heads_eval).max() < 1e-4


def test_every_rotation_mode_reads_and_writes_the_same_pose(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    io = addon("blender_io")
    first, last = io.frame_range(obj, "ACTION")
    before = io.read_take(obj, first, last)
    sample = np.linspace(0, len(before.frames) - 1, 10).astype(int)
    reference = io.evaluated_joint_heads_tails(obj, before.frames[sample])
    modes = ["QUATERNION", "AXIS_ANGLE", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]
    bones = list(before.rig.bone_names)
    for k, name in enumerate(bones):  # give the bones every mode, and write their rotations in it
        obj.pose.bones[name].rotation_mode = modes[k % len(modes)]
    changed = io.read_take(obj, first, last)  # the new modes have no keys yet: Blender uses the static values
    assert _against_blender(obj, changed, sample) < 1e-4
    take = io.ArmatureTake(
        changed.rig,
        before.frames,
        before.rotations,
        before.translations,
        [np.zeros((len(before.frames), 3 if len(m) == 3 else 4)) for m in changed.rig.rotation_modes],
        before.root_matrix,
        "fast",
        set(),
        before.missing_rotation,
        before.missing_location,
    )
    for k, mode in enumerate(changed.rig.rotation_modes):  # continuity references in each mode
        take.rotation_values[k] = io.rotations_to_mode(before.rotations[:, k], mode)
    every = list(range(len(bones)))
    plans = io.plan_write(
        obj, take, io.rotations_in_modes(take, before.rotations, every), before.translations, every, [0]
    )
    io.apply_write(obj, plans)
    after = io.read_take(obj, first, last)
    assert after.path == "fast", after.reasons
    heads, tails = io.evaluated_joint_heads_tails(obj, before.frames[sample])
    assert max(np.abs(heads - reference[0]).max(), np.abs(tails - reference[1]).max()) < 1e-3  # cm
    assert np.abs(after.rotations - before.rotations).max() < 1e-5


def test_gaps_in_the_keys_are_read_as_missing_joints(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    io = addon("blender_io")
    for fc in addon("blender_io").action_fcurves(obj):
        if fc.data_path == 'pose.bones["lThigh"].rotation_euler':
            for key in [k for k in fc.keyframe_points if 100 <= k.co[0] <= 159][::-1]:
                fc.keyframe_points.remove(key)
    take = io.read_take(obj, 1, 344)
    assert take.path == "fast" and ("lThigh", "rotation_euler") in take.dense_channels
    from eld_blender.core.jointset import CMU_BVH_JOINT_MAP, MODEL_JOINTS

    missing = take.missing_joints(CMU_BVH_JOINT_MAP.resolve(take.rig.bone_names))
    lost = [MODEL_JOINTS.index(j) for j in ("lShin", "lFoot", "lFoot_end")]  # the thigh turns all three
    for j in lost:
        assert np.array_equal(np.flatnonzero(missing[:, j]) + 1, np.arange(100, 160))
    assert missing.sum() == 3 * 60


def test_reading_changes_nothing(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    before = keys_snapshot(obj)
    frame = bpy.context.scene.frame_current
    io = addon("blender_io")
    io.read_take(obj, 1, 344, force_evaluated=True)
    assert same_keys(before, keys_snapshot(obj)) and bpy.context.scene.frame_current == frame


def test_constraints_and_nla_take_the_evaluated_path_and_still_match_blender(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    io = addon("blender_io")
    constraint = obj.pose.bones["lForeArm"].constraints.new("COPY_ROTATION")
    constraint.target, constraint.subtarget, constraint.influence = obj, "rForeArm", 0.5
    take = io.read_take(obj, 1, 344)
    assert take.path == "evaluated" and io.Reason("constraints", "constraints on lForeArm") in take.reasons
    sample = np.linspace(0, 343, 12).astype(int)
    assert _against_blender(obj, take, sample) < 1e-4
    obj.pose.bones["lForeArm"].constraints.remove(constraint)
    track = obj.animation_data.nla_tracks.new()  # the same take, pushed under it on the NLA
    track.strips.new("base", 1, obj.animation_data.action.copy())
    take = io.read_take(obj, 1, 344)
    assert take.path == "evaluated" and [r.code for r in take.reasons] == ["nla"]
    assert _against_blender(obj, take, sample) < 1e-4


def test_writing_keeps_sparse_key_frames_and_their_interpolation(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    for fc in addon("blender_io").action_fcurves(obj):  # hand-keyed look: every 6th frame, Bezier
        for key in [k for k in fc.keyframe_points if int(round(k.co[0])) % 6 != 1][::-1]:
            fc.keyframe_points.remove(key)
        for key in fc.keyframe_points:
            key.interpolation = "BEZIER"
        fc.update()
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    after = keys_snapshot(obj)
    assert before.keys() == after.keys()
    for path in before:
        frames_before, frames_after = before[path][0].reshape(-1, 2)[:, 0], after[path][0].reshape(-1, 2)[:, 0]
        assert np.array_equal(frames_before, frames_after), path  # the same frames: none added
        assert np.array_equal(before[path][3], after[path][3]), path  # the same interpolation
    summary = json.loads(bpy.data.objects["02_01"].eld_last_summary)
    assert summary["read_path"] == "fast" and summary["gaps_filled"] == 0  # sparse is not missing


def test_a_custom_frame_range_leaves_keys_outside_it_alone(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", frame_range="CUSTOM", frame_start=100, frame_end=220) == {
        "FINISHED"
    }
    after = keys_snapshot(obj)
    changed_frames = set()
    for path in before:
        co_before, co_after = before[path][0].reshape(-1, 2), after[path][0].reshape(-1, 2)
        assert np.array_equal(co_before[:, 0], co_after[:, 0])
        changed_frames |= set(co_before[co_before[:, 1] != co_after[:, 1], 0].astype(int))
    assert changed_frames and min(changed_frames) >= 100 and max(changed_frames) <= 220


def test_a_plain_bvh_import_is_cleaned_on_the_fast_paths_where_this_blender_keeps_its_curves(
    blender, cmu_dir, tmp_path
):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    action, anim = obj.animation_data.action, obj.animation_data
    curves = addon("blender_io").action_fcurves(obj)
    paths = {(fc.data_path, fc.array_index) for fc in curves}
    assert len(paths) == 3 * len(obj.pose.bones) + 3  # every bone's rotation, and the root's location
    if bpy.app.version >= (4, 4, 0):  # layered: the curves are the channelbag of the object's slot
        assert anim.action_slot is not None
        bag = action.layers[0].strips[0].channelbag(anim.action_slot)
        assert {(fc.data_path, fc.array_index) for fc in bag.fcurves} == paths
    else:
        assert {(fc.data_path, fc.array_index) for fc in action.fcurves} == paths
    if bpy.app.version >= (5, 0, 0):
        assert not hasattr(action, "fcurves")  # removed in 5.0: nothing may lean on it
    for fc in curves:
        fc.update()  # the BVH importer leaves every handle at (0, 0): placed here, as any edit in Blender would
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", keep_original=False) == {"FINISHED"}
    summary = json.loads(obj.eld_last_summary)
    assert summary["read_path"] == "fast" and summary["frames"] == 344
    after = keys_snapshot(obj)
    assert after.keys() == before.keys()  # written back into the same curves, one key per frame kept
    assert all(len(after[k][0]) == len(before[k][0]) for k in before)
    assert not same_keys(before, after)
    for fc in addon("blender_io").action_fcurves(obj):
        fc.update()  # Blender's own sort and handle placement: the written handles are already where it puts them
    assert same_keys(after, keys_snapshot(obj))


def test_keys_between_frames_are_read_fast_as_blender_plays_them_and_easing_steps_the_scene(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    io = addon("blender_io")
    rng = np.random.default_rng(5)
    for n, fc in enumerate(io.action_fcurves(obj)):  # hand-keyed looks: every few frames, each interpolation
        every = 3 + n % 9
        for key in [k for k in fc.keyframe_points if int(round(k.co[0])) % every != 1][::-1]:
            fc.keyframe_points.remove(key)
        kinds = ("BEZIER", "LINEAR", "CONSTANT", "BEZIER")
        for i, key in enumerate(fc.keyframe_points):
            key.interpolation = kinds[(i + n) % 4]
            if n % 5 == 0:  # free handles, some reaching past the neighbouring key: Blender shortens them
                key.handle_left_type = key.handle_right_type = "FREE"
                reach = rng.uniform(0.2, 2.0) * every
                key.handle_left = (key.co[0] - reach, key.co[1] + rng.normal(0, 5))
                key.handle_right = (key.co[0] + reach, key.co[1] + rng.normal(0, 5))
        fc.update()
    take = io.read_take(obj, 1, 344)
    assert take.path == "fast", take.reasons
    sample = np.arange(0, 344, 7)
    assert _against_blender(obj, take, sample) < 0.01  # cm: Blender solves each Bezier in single precision
    fc = next(iter(io.action_fcurves(obj)))
    fc.keyframe_points[3].interpolation = "SINE"
    take = io.read_take(obj, 1, 344)
    assert take.path == "evaluated" and [r.code for r in take.reasons] == ["sparse"]


def test_object_keys_that_hold_it_in_place_keep_the_fast_path_and_moving_ones_step_the_scene(
    blender, cmu_dir, tmp_path
):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    io = addon("blender_io")
    obj.location = (1.0, 2.0, 3.0)
    for frame in (1, 344):  # as an FBX import keys the object: where it stands
        obj.keyframe_insert("location", frame=frame)
    take = io.read_take(obj, 1, 344)
    assert take.path == "fast", take.reasons
    obj.location = (1.0, 2.0, 30.0)
    obj.keyframe_insert("location", frame=344)  # now it moves
    take = io.read_take(obj, 1, 344)
    assert take.path == "evaluated" and [r.code for r in take.reasons] == ["object"]
