"""The operator "Denoise Selected Action" on real CMU takes, through the real Blender."""

import json

import bpy
import numpy as np
import pytest

from eld_blender.core.jointset import LEFT_KNEE, MODEL_JOINTS
from eld_blender.core.metrics import masked_rmse_cm, rmse_cm
from eld_blender.core.protocols import PROTOCOLS, clean_rigged, rigged_case
from eld_blender.inference import load_model

from .takes import addon, fcurves, import_bvh, import_motion, keys_snapshot, model_positions_in_blender, same_keys

PROTOCOL = {p.name: p for p in PROTOCOLS}


def _delete_keys(obj, data_path: str, frames) -> None:
    wanted = set(int(f) for f in frames)
    for fc in fcurves(obj):
        if fc.data_path == data_path:
            for key in [k for k in fc.keyframe_points if int(round(k.co[0])) in wanted][::-1]:
                fc.keyframe_points.remove(key)


@pytest.mark.parametrize("protocol", ["snr10", "jitter1cm"])
def test_operator_cleans_a_real_take_and_agrees_with_evaluate(blender, cmu_dir, tmp_path, protocol):
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL[protocol])
    obj = import_motion(case.noisy, tmp_path, "noisy")
    frames = np.arange(1, case.noisy.n_frames + 1)
    noisy = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    cleaned = model_positions_in_blender(obj, frames)
    expected = clean_rigged(case, load_model("eld"))  # model_export/evaluate.py's path, no Blender
    ours, theirs, before = rmse_cm(cleaned, case.truth), rmse_cm(expected, case.truth), rmse_cm(noisy, case.truth)
    print(f"{protocol}: noisy {before:.3f} cm, operator {ours:.3f} cm, evaluate {theirs:.3f} cm")
    assert ours < 0.8 * before and theirs < 0.8 * before
    assert abs(ours - theirs) <= 0.01 * theirs


def test_missing_leg_keys_are_filled_closer_than_blenders_interpolation(blender, cmu_dir, tmp_path):
    """The left leg's rotation keys lost for 60 frames in every 120: the knee, ankle and foot are
    filled by the model and keyed again."""
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["snr20"])
    obj = import_motion(case.noisy, tmp_path, "noisy")
    frames = np.arange(1, case.noisy.n_frames + 1)
    rng = np.random.default_rng(7)
    from eld_blender.core.corruption import gap_mask

    gaps = gap_mask(len(frames), len(MODEL_JOINTS), LEFT_KNEE, 60, rng)[:, LEFT_KNEE]
    _delete_keys(obj, 'pose.bones["lThigh"].rotation_euler', frames[gaps])
    leg = [MODEL_JOINTS.index(j) for j in ("lShin", "lFoot", "lFoot_end")]
    lost = np.zeros((len(frames), len(MODEL_JOINTS)), bool)
    lost[np.ix_(gaps, leg)] = True
    noisy = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    cleaned = model_positions_in_blender(obj, frames)
    before, after = masked_rmse_cm(noisy, case.truth, lost), masked_rmse_cm(cleaned, case.truth, lost)
    print(f"lost leg joints: interpolated keys {before:.2f} cm, filled {after:.2f} cm")
    assert after < 7.0 and after < 0.7 * before  # measured: 9.6 cm interpolated, 6.5 cm filled
    thigh = [fc for fc in fcurves(obj) if fc.data_path == 'pose.bones["lThigh"].rotation_euler']
    assert all(len(fc.keyframe_points) == len(frames) for fc in thigh)  # the gap is keyed again
    assert json.loads(obj.eld_last_summary)["gaps_filled"] == 3 * gaps.sum()


def test_denoise_is_undone_by_one_undo_and_redone_by_redo(blender, cmu_dir, tmp_path):
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["snr10"])
    import_motion(case.noisy, tmp_path, "noisy")
    bpy.ops.ed.undo_push(message="imported")  # undo is off at start-up in background mode
    bpy.context.scene.frame_current = 42  # a marker step: one undo must stop right after it
    bpy.ops.ed.undo_push(message="marker")
    before = keys_snapshot(bpy.context.object)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True) == {"FINISHED"}
    after = keys_snapshot(bpy.context.object)
    assert not same_keys(before, after)
    bpy.ops.ed.undo()
    obj = bpy.data.objects["noisy"]  # references are stale after undo: look it up again
    assert same_keys(before, keys_snapshot(obj))
    assert bpy.context.scene.frame_current == 42  # exactly one step undone
    assert "noisy (original)" not in bpy.data.actions
    bpy.ops.ed.redo()
    obj = bpy.data.objects["noisy"]
    assert same_keys(after, keys_snapshot(obj))


def _no_undo_denoise():
    """The same operator class without 'UNDO' in bl_options: the negative control."""
    base = addon("ops").ANIM_OT_eld_denoise
    return type(
        "ANIM_OT_eld_denoise_no_undo", (base,), {"bl_idname": "anim.eld_denoise_no_undo", "bl_options": {"REGISTER"}}
    )


def test_without_undo_flag_undo_does_not_restore_the_action(blender, cmu_dir, tmp_path):
    no_undo = _no_undo_denoise()
    bpy.utils.register_class(no_undo)
    try:
        case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["snr10"])
        import_motion(case.noisy, tmp_path, "noisy")
        bpy.ops.ed.undo_push(message="imported")
        bpy.context.scene.frame_current = 42
        bpy.ops.ed.undo_push(message="marker")
        assert bpy.ops.anim.eld_denoise_no_undo("EXEC_DEFAULT", True) == {"FINISHED"}
        bpy.ops.ed.undo()
        # No step was pushed for the denoise: the undo took back the marker step instead.
        assert bpy.context.scene.frame_current != 42
    finally:
        bpy.utils.unregister_class(no_undo)


def test_strength_zero_keeps_the_motion_and_keep_original_keeps_a_copy(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    frames = np.arange(1, 345, 7)
    before_keys = keys_snapshot(obj)
    before = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", strength=0.0) == {"FINISHED"}
    assert np.abs(model_positions_in_blender(obj, frames) - before).max() < 1e-3  # cm
    original = obj.eld_original_action
    assert original is not None and original.use_fake_user and original.name == "02_01 (original)"
    copy = keys_snapshot_of_action(obj, original)
    assert same_keys(before_keys, copy)


def keys_snapshot_of_action(obj, action):
    anim = obj.animation_data
    current = anim.action
    addon("blender_io").assign_action(obj, action)
    try:
        return keys_snapshot(obj)
    finally:
        anim.action = current


def test_selected_bones_only_leaves_the_other_bones_untouched(blender, cmu_dir, tmp_path):
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["snr10"])
    obj = import_motion(case.noisy, tmp_path, "noisy")
    select = {"lThigh", "lShin"}
    io = addon("blender_io")
    for bone in obj.pose.bones:  # 5.0 selects pose bones, 4.2 bones
        target = bone if "select" in bpy.types.PoseBone.bl_rna.properties else bone.bone
        target.select = bone.name in select
    assert io.selected_bone_names(obj) == select
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", only_selected=True) == {"FINISHED"}
    after = keys_snapshot(obj)
    changed = {path.split('"')[1] for path, _ in after if not same_keys({0: before[path, _]}, {0: after[path, _]})}
    assert changed == select


MIXAMO_NAMES = {
    "hip": "Hips", "abdomen": "Spine1", "chest": "Spine2", "neck": "Neck", "head": "Head",
    "rShldr": "RightArm", "rForeArm": "RightForeArm", "rHand": "RightHand",
    "lShldr": "LeftArm", "lForeArm": "LeftForeArm", "lHand": "LeftHand",
    "rThigh": "RightUpLeg", "rShin": "RightLeg", "rFoot": "RightFoot",
    "lThigh": "LeftUpLeg", "lShin": "LeftLeg", "lFoot": "LeftFoot",
}  # fmt: skip


def test_a_mixamo_named_rig_is_mapped_automatically_and_unmapped_joints_go_in_missing(blender, cmu_dir, tmp_path):
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["snr10"])
    obj = import_motion(case.noisy, tmp_path, "noisy")
    frames = np.arange(1, case.noisy.n_frames + 1)
    noisy = model_positions_in_blender(obj, frames)
    for old, new in MIXAMO_NAMES.items():
        obj.data.bones[old].name = "mixamorig:" + new  # F-curve paths follow the rename
    joint_map = addon("denoise").joint_map_for(obj, "AUTO")
    assert joint_map.name == "mixamo"
    resolved = joint_map.resolve([b.name for b in obj.data.bones])
    assert int(resolved.mapped.sum()) == 20  # no ToeBase bones in this rig; the knuckles are the hands' tails
    untouched = {k: v for k, v in keys_snapshot(obj).items() if "Collar" in k[0] or "Toe" in k[0]}
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    after = keys_snapshot(obj)
    assert same_keys(untouched, {k: after[k] for k in untouched})  # unmapped bones keep their keys
    for old, new in MIXAMO_NAMES.items():
        obj.data.bones["mixamorig:" + new].name = old
    cleaned = model_positions_in_blender(obj, frames)
    assert rmse_cm(cleaned, case.truth) < 0.8 * rmse_cm(noisy, case.truth)


def test_custom_joint_map_on_the_armature_is_used(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    assert bpy.ops.anim.eld_joint_map_from_preset("EXEC_DEFAULT", preset="cmu_bvh") == {"FINISHED"}
    assert len(obj.data.eld_joint_map) == len(MODEL_JOINTS)
    for item in obj.data.eld_joint_map:
        if item.joint in ("lHand", "lHand_end"):
            item.bone = ""  # the user unmaps the left hand
    joint_map = addon("denoise").joint_map_for(obj, "CUSTOM")
    assert set(MODEL_JOINTS) - set(joint_map.points) == {"lHand", "lHand_end"}
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", joint_map="CUSTOM") == {"FINISHED"}
    after = keys_snapshot(obj)
    hand = ('pose.bones["lHand"].rotation_euler', 0)
    forearm = ('pose.bones["lForeArm"].rotation_euler', 0)
    assert same_keys({0: before[hand]}, {0: after[hand]})  # unmapped: untouched
    assert not same_keys({0: before[forearm]}, {0: after[forearm]})


def test_progress_goes_through_every_stage(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    seen = []
    summary = addon("denoise").denoise_armature(obj, progress=lambda stage, fraction: seen.append((stage, fraction)))
    stages = [s for s, _ in seen]
    for stage in ("read", "detect", "infer", "solve", "write"):
        assert stage in stages
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert set(summary["timings"]) >= {"read", "infer", "enforce", "solve", "write"}


def test_a_take_shorter_than_the_window_is_cleaned(blender, cmu_dir, tmp_path):
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["snr10"])
    short = case.noisy.frames(0, 60)
    obj = import_motion(short, tmp_path, "short")
    frames = np.arange(1, 61)
    noisy = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    cleaned = model_positions_in_blender(obj, frames)
    assert rmse_cm(cleaned, case.truth[:60]) < 0.8 * rmse_cm(noisy, case.truth[:60])


def _key_count(obj) -> int:
    return sum(len(fc.keyframe_points) for fc in fcurves(obj))


def test_keep_foot_contacts_holds_planted_feet_through_the_operator_and_undoes(blender, cmu_dir, tmp_path):
    """02_10 (everyday, mostly standing) at 30 fps with 1 cm jitter: with Keep Foot Contacts (the
    default) the feet slide under 0.6x as much on the clean take's contacts as with it off, the
    RMSE no more than 1% above, and one undo gives back the keys exactly."""
    from eld_blender.core.contacts import contact_frames
    from eld_blender.core.metrics import contact_slides_cm

    case = rigged_case(cmu_dir / "02_10.bvh.gz", PROTOCOL["jitter1cm"], fps=30.0)
    frames = np.arange(1, case.noisy.n_frames + 1)
    contacts = contact_frames(case.truth, 30.0)
    off = import_motion(case.noisy, tmp_path, "off")
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", keep_foot_contacts=False) == {"FINISHED"}
    plain = model_positions_in_blender(off, frames)
    held_obj = import_motion(case.noisy, tmp_path, "held")
    bpy.ops.ed.undo_push(message="imported")
    bpy.context.scene.frame_current = 42
    bpy.ops.ed.undo_push(message="marker")
    before = keys_snapshot(held_obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True) == {"FINISHED"}
    held = model_positions_in_blender(bpy.data.objects["held"], frames)
    skate = [contact_slides_cm(p, contacts, 30.0).mean() for p in (plain, held)]
    print(f"Keep Foot Contacts, 30 fps: skate {skate[0]:.3f} -> {skate[1]:.3f} cm a frame, RMSE "
          f"{rmse_cm(plain, case.truth):.3f} -> {rmse_cm(held, case.truth):.3f} cm")  # fmt: skip
    assert skate[1] < 0.6 * skate[0], skate
    assert rmse_cm(held, case.truth) <= 1.01 * rmse_cm(plain, case.truth)
    bpy.ops.ed.undo()
    assert same_keys(before, keys_snapshot(bpy.data.objects["held"]))


def test_reduce_keys_keeps_every_joint_within_the_tolerance_with_fewer_keys_and_undoes(blender, cmu_dir, tmp_path):
    case = rigged_case(cmu_dir / "02_01.bvh", PROTOCOL["jitter1cm"])
    frames = np.arange(1, case.noisy.n_frames + 1)
    full = import_motion(case.noisy, tmp_path, "full")
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    full_joints, full_keys = model_positions_in_blender(full, frames), _key_count(full)
    reduced = import_motion(case.noisy, tmp_path, "reduced")
    bpy.ops.ed.undo_push(message="imported")
    bpy.context.scene.frame_current = 42
    bpy.ops.ed.undo_push(message="marker")
    before = keys_snapshot(reduced)
    tolerance_cm = 0.5
    result = bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True, reduce_keys=True, key_tolerance_cm=tolerance_cm)
    assert result == {"FINISHED"}
    reduced = bpy.data.objects["reduced"]
    summary = json.loads(reduced.eld_last_summary)
    stray_cm = np.linalg.norm(model_positions_in_blender(reduced, frames) - full_joints, axis=-1).max()
    stray_cm *= summary["cm_per_unit"]  # the summary's cm
    kept = _key_count(reduced) / full_keys
    share = summary["keys_kept_share"]
    print(f"reduce keys at {tolerance_cm} cm: {share:.0%} of the frames keyed ({kept:.0%} of the action's keys, "
          f"the unmapped bones' included), joints within {stray_cm:.3f} cm")  # fmt: skip
    assert stray_cm <= tolerance_cm + 1e-3  # Blender plays the kept keys as the reduction did
    assert abs(stray_cm - summary["reduce_keys_error_cm"]) < 1e-3
    assert share < 0.5 and kept < 0.85 and "keys reduced to" in addon("denoise").summary_line(summary)
    bpy.ops.ed.undo()
    assert same_keys(before, keys_snapshot(bpy.data.objects["reduced"]))
