"""Every bad input gets a clear message and leaves the user's action exactly as it was."""

import json

import bpy
import numpy as np
import pytest

from .takes import addon, fcurves, import_bvh, keys_snapshot, same_keys


@pytest.fixture
def take(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    return obj, keys_snapshot(obj)


def _fails_cleanly(obj, before, match, **options):
    """The operator reports ``match`` as an error, returns CANCELLED, and changed nothing."""
    with pytest.raises(RuntimeError, match=match):  # an ERROR report raises in bpy.ops calls
        bpy.ops.anim.eld_denoise("EXEC_DEFAULT", **options)
    assert same_keys(before, keys_snapshot(obj))
    assert not [a for a in bpy.data.actions if a.name.endswith("(original)")]
    assert obj.eld_last_summary == ""


def test_nothing_selected_is_refused_by_poll(take):
    bpy.context.view_layer.objects.active = None
    assert not bpy.ops.anim.eld_denoise.poll()
    with pytest.raises(RuntimeError, match="Select an armature with an action"):
        bpy.ops.anim.eld_denoise("EXEC_DEFAULT")


def test_an_armature_without_action_is_refused_by_poll(take):
    obj, _ = take
    obj.animation_data.action = None
    with pytest.raises(RuntimeError, match="has no action"):
        bpy.ops.anim.eld_denoise("EXEC_DEFAULT")


def test_unmapped_bones_are_reported(take):
    obj, before = take
    for bone in obj.data.bones:
        bone.name = "Bone." + bone.name  # F-curve paths follow the rename
    before = keys_snapshot(obj)
    _fails_cleanly(obj, before, r"only 0 of the model's 22 joints are mapped")


def _set_nan_keys(obj, data_path, index, frames):
    for fc in fcurves(obj):
        if fc.data_path == data_path and fc.array_index == index:
            co = addon("blender_io").curve_keys(fc)
            co[np.isin(np.round(co[:, 0]).astype(int), frames), 1] = np.nan
            fc.keyframe_points.foreach_set("co", co.reshape(-1))
            fc.update()


def test_nan_keys_are_refused_without_fill_gaps_and_filled_with_it(take):
    obj, _ = take
    _set_nan_keys(obj, 'pose.bones["rForeArm"].rotation_euler', 1, range(200, 206))
    before = keys_snapshot(obj)
    _fails_cleanly(obj, before, "missing or NaN keys", fill_gaps=False)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", fill_gaps=True) == {"FINISHED"}
    after = keys_snapshot(obj)
    assert all(np.isfinite(arrays[0]).all() for arrays in after.values())
    assert json.loads(obj.eld_last_summary)["gaps_filled"] == 12  # rHand and rHand_end, 6 frames


def test_a_range_of_two_frames_is_refused(take):
    obj, before = take
    _fails_cleanly(obj, before, "fewer than 3 frames", frame_range="CUSTOM", frame_start=10, frame_end=11)


def test_constraints_are_refused(take):
    obj, before = take
    constraint = obj.pose.bones["lShin"].constraints.new("COPY_ROTATION")
    constraint.target = obj
    constraint.subtarget = "rShin"
    _fails_cleanly(obj, before, r"constraints on lShin.*Bake the action")


def test_drivers_are_refused(take):
    obj, _ = take
    driver = obj.driver_add('pose.bones["rCollar"].rotation_euler', 0)
    driver.driver.expression = "0.1"
    before = keys_snapshot(obj)
    _fails_cleanly(obj, before, r"drivers on rCollar")


def test_constraints_and_drivers_on_bones_that_place_no_joint_do_not_stop_the_cleanup(take):
    """A finger's constraint or driver moves no model joint and no key the cleanup writes: the take
    is read on the fast path (those bones are not read), cleaned, and the fingers keep their keys."""
    obj, before = take
    constraint = obj.pose.bones["lThumb1"].constraints.new("COPY_ROTATION")
    constraint.target, constraint.subtarget = obj, "rThumb1"
    driver = obj.driver_add('pose.bones["rIndex1"].rotation_euler', 0)
    driver.driver.expression = "0.1"
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    summary = json.loads(obj.eld_last_summary)
    assert summary["read_path"] == "fast"
    after = keys_snapshot(obj)
    fingers = [path for path in before if "Thumb" in path[0] or "Index" in path[0]]
    mapped = [path for path in before if '"lShin"' in path[0]]
    assert fingers and all(np.array_equal(before[p][0], after[p][0]) for p in fingers)
    assert mapped and not all(np.array_equal(before[p][0], after[p][0]) for p in mapped)


def test_an_ik_constraint_on_a_bone_that_places_no_joint_is_refused_it_moves_the_arm(take):
    """IK moves the chain above its owner: on a finger it turns the hand and the arm."""
    obj, before = take
    constraint = obj.pose.bones["lIndex2"].constraints.new("IK")
    constraint.target, constraint.subtarget = obj, "rIndex2"
    _fails_cleanly(obj, before, r"an IK constraint on lIndex2, which moves the bones above it")


def test_a_corrupt_model_file_is_reported(take, tmp_path):
    obj, before = take
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"\x08\x07not an onnx model" * 50)
    prefs = bpy.context.preferences.addons[addon().__name__].preferences
    prefs.custom_model_path = str(broken)
    _fails_cleanly(obj, before, "cannot load model broken.onnx", model="CUSTOM")
    prefs.custom_model_path = str(tmp_path / "absent.onnx")
    _fails_cleanly(obj, before, "model file not found", model="CUSTOM")
    prefs.custom_model_path = ""
    _fails_cleanly(obj, before, "no custom model file is set", model="CUSTOM")


def test_a_read_only_linked_action_is_refused(take, tmp_path):
    obj, _ = take
    library = tmp_path / "library.blend"
    obj.animation_data.action.use_fake_user = True
    bpy.ops.wm.save_as_mainfile(filepath=str(library))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    from .conftest import enable_addon

    enable_addon()
    with bpy.data.libraries.load(str(library), link=True) as (data_from, data_to):
        data_to.actions = ["02_01"]
        data_to.objects = ["02_01"]
    linked_obj = data_to.objects[0]
    local = linked_obj.copy()  # a local armature playing a linked, read-only action
    local.data = linked_obj.data.copy()
    bpy.context.scene.collection.objects.link(local)
    local.animation_data.action = data_to.actions[0]
    assert local.animation_data.action.library is not None
    bpy.context.view_layer.objects.active = local
    before = keys_snapshot(local)
    _fails_cleanly(local, before, "is linked from .*library.blend.* make it local first")


def test_a_blended_action_is_refused(take):
    obj, before = take
    obj.animation_data.action_influence = 0.5
    _fails_cleanly(obj, before, "the action is blended")


def test_a_range_past_the_keys_adds_no_keys(take):
    obj, before = take
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", frame_range="CUSTOM", frame_start=1, frame_end=400) == {"FINISHED"}
    after = keys_snapshot(obj)
    for path in before:  # the take ends at frame 344: nothing is invented after it
        assert np.array_equal(before[path][0].reshape(-1, 2)[:, 0], after[path][0].reshape(-1, 2)[:, 0])
    assert json.loads(obj.eld_last_summary)["gaps_filled"] == 0


def test_an_action_without_a_slot_is_refused_on_layered_actions(take):
    obj, before = take
    anim = obj.animation_data
    if not hasattr(anim, "action_slot"):  # Blender 4.2/4.3: actions have no slots; the action alone is cleaned
        assert hasattr(anim.action, "fcurves") and bpy.app.version < (4, 4, 0)
        assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
        assert not same_keys(before, keys_snapshot(obj))
        return
    anim.action_slot = None
    with pytest.raises(RuntimeError, match="has no slot"):
        bpy.ops.anim.eld_denoise("EXEC_DEFAULT")
    anim.action_slot = anim.action.slots[0]
    assert same_keys(before, keys_snapshot(obj))
