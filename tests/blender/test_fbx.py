"""An FBX take end to end through the batch: a Mixamo-named rig at 30 fps, in metres, as Blender's
FBX exporter writes it, cleaned by ``python -m eld_blender.batch`` and written back as FBX."""

import json
import os
import subprocess
import sys

import bpy
import numpy as np

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.jointset import motion_model_positions
from eld_blender.core.metrics import rmse_cm
from eld_blender.core.protocols import motion_at_rate

from .rigs import STYLES, bake, build_rig, world_from_bvh_cm
from .takes import REPO, addon, fcurves

FPS = 30.0


def _read_back(path):
    """The armature of an FBX file as Blender's importer reads it: names, transforms, rest, joints (world)."""
    io = addon("blender_io")
    io.open_empty()
    io.import_fbx(path)
    (obj,) = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    scene = bpy.context.scene
    first, last = io.action_frames(obj)
    frames = np.arange(first, last + 1)
    joint_map = addon("denoise").joint_map_for(obj, "AUTO")
    heads = {b.name: np.array(b.head_local) for b in obj.data.bones}
    # An armature without a mesh has no bind pose in FBX: the importer rests it in the pose it was
    # exported in. What a rig is made of, its bone lengths and the joints' distances to their parent's, stays.
    rest = np.array([[b.length, np.linalg.norm(heads[b.name] - heads[b.parent.name]) if b.parent else 0.0]
                     for b in obj.data.bones])  # fmt: skip
    return dict(
        names=[b.name for b in obj.data.bones], parents=[b.parent.name if b.parent else None for b in obj.data.bones],
        object=np.array(obj.matrix_world), rest=rest, fps=scene.render.fps / scene.render.fps_base,
        frames=(first, last), joint_map=joint_map.name, modes={b.rotation_mode for b in obj.pose.bones},
        joints=io.evaluated_model_joints(obj, frames, joint_map), curves=len(fcurves(obj)),
    )  # fmt: skip


def test_a_mixamo_fbx_take_is_cleaned_by_the_batch_and_keeps_its_names_scale_and_axes(blender, cmu_dir, tmp_path):
    style = STYLES["mixamo"]  # mixamorig: names, cm bones under an object scaled to metres, turned +90 about X
    clean = motion_at_rate(read_bvh(cmu_dir / "14_12.bvh.gz").frames(CMU_LEAD_IN_FRAMES), FPS)
    truth = motion_model_positions(clean)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = int(FPS), 1.0
    obj = build_rig(style, clean, "Armature")
    bake(obj, world_from_bvh_cm(truth, style), jitter_deg=1.0, seed=3)
    source, out = tmp_path / "mixamo_take.fbx", tmp_path / "out"
    bpy.ops.export_scene.fbx(filepath=str(source), add_leaf_bones=False)  # as a user exports it
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "user")
    run = subprocess.run(
        [sys.executable, "-m", "eld_blender.batch", str(source), "-o", str(out), "--report", str(tmp_path / "r.json"),
         "--jobs", "1", "--quiet"], cwd=REPO, env=env, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    record = json.loads((tmp_path / "r.json").read_text())["files"][0]
    assert record["status"] == "ok" and record["fps"] == FPS and record["joints_mapped"] == 22
    assert record["read_path"] == "fast" and record["gaps_filled"] == 0  # the exporter's thinned keys are no gaps
    assert record["fbx_written_by"] == "numpy curves"  # not Blender's frame-by-frame bake
    before, after = _read_back(source), _read_back(out / "mixamo_take.fbx")
    assert after["names"] == before["names"] and after["names"][0] == "mixamorig:Hips"
    assert after["parents"] == before["parents"] and after["joint_map"] == "mixamo"
    np.testing.assert_allclose(after["object"], before["object"], atol=1e-6)  # the object's scale and axes
    np.testing.assert_allclose(after["rest"], before["rest"], rtol=1e-5, atol=1e-4)  # the rig's proportions
    assert after["fps"] == before["fps"] == FPS and after["frames"] == before["frames"]
    assert after["modes"] == before["modes"] and after["curves"] == before["curves"]
    to_cm = 1.0 / (style.data_units_per_cm * style.object_scale)
    reference = world_from_bvh_cm(truth, style)[: len(before["joints"])]
    noisy, cleaned = rmse_cm(before["joints"], reference) * to_cm, rmse_cm(after["joints"], reference) * to_cm
    print(f"Mixamo FBX at 30 fps, {len(reference)} frames: 1 degree jitter {noisy:.2f} cm -> {cleaned:.2f} cm")
    assert cleaned < 0.8 * noisy


def _mixamo_scene(cmu_dir, frames: int = 240):
    style = STYLES["mixamo"]
    clean = motion_at_rate(read_bvh(cmu_dir / "14_12.bvh.gz").frames(CMU_LEAD_IN_FRAMES), FPS).frames(0, frames)
    addon("blender_io").open_empty()
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = int(FPS), 1.0
    obj = build_rig(style, clean, "Armature")
    bake(obj, world_from_bvh_cm(motion_model_positions(clean), style), jitter_deg=1.0, seed=5)
    return obj


def test_the_numpy_curves_write_the_take_blender_bakes(blender, cmu_dir, tmp_path):
    """The same scene written by the numpy curves and by Blender's own bake reads back as the same
    take: every joint on every frame, the rig, the object and the curves."""
    _mixamo_scene(cmu_dir)
    fbx_io, io = addon("fbx_io"), addon("blender_io")
    source = tmp_path / "source.fbx"
    bpy.ops.export_scene.fbx(filepath=str(source), add_leaf_bones=False)
    io.open_empty()
    io.import_fbx(source)  # as the batch has it: the take imported from a file
    (obj,) = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    first, last = io.action_frames(obj)
    scene_joints = io.evaluated_model_joints(
        obj, np.arange(first, last + 1), addon("denoise").joint_map_for(obj, "AUTO")
    )
    assert fbx_io.export_fbx(tmp_path / "numpy.fbx") == "numpy curves"
    io.export_fbx(tmp_path / "baked.fbx")
    assert obj.animation_data.action.use_frame_range is False  # the two-frame export's range undone
    ours, blenders = _read_back(tmp_path / "numpy.fbx"), _read_back(tmp_path / "baked.fbx")
    for key in ("names", "parents", "fps", "frames", "joint_map", "modes", "curves"):
        assert ours[key] == blenders[key], key
    np.testing.assert_allclose(ours["object"], blenders["object"], atol=1e-9)
    np.testing.assert_allclose(ours["rest"], blenders["rest"], rtol=1e-6, atol=1e-6)
    size = np.abs(scene_joints).max()
    ours_off, blenders_off = (np.abs(r["joints"] - scene_joints).max() / size for r in (ours, blenders))
    print(f"largest joint offset from the scene, of its size: numpy curves {ours_off:.2e}, "
          f"Blender's bake {blenders_off:.2e}")  # fmt: skip
    assert ours_off < 1e-5  # float32 in the file
    assert ours_off <= blenders_off  # Blender's bake thins the keys it writes


def test_a_scene_the_numpy_curves_do_not_cover_is_baked_by_blender(blender, cmu_dir, tmp_path, monkeypatch):
    obj = _mixamo_scene(cmu_dir, frames=60)
    fbx_io = addon("fbx_io")
    with monkeypatch.context() as patch:  # curves that miss Blender's two baked frames are not written
        curves = fbx_io.bone_curves
        patch.setattr(fbx_io, "bone_curves", lambda *a: (curves(*a)[0], curves(*a)[1] + 0.5))
        how = fbx_io.export_fbx(tmp_path / "off.fbx")
        assert how.startswith("Blender's bake (") and "Lcl Rotation differs from Blender's by 0.5" in how, how
    spare = obj.animation_data.action.copy()  # a second take: Blender's exporter writes every action
    how = fbx_io.export_fbx(tmp_path / "two.fbx")
    assert how == "Blender's bake (not one armature with one action)"
    bpy.data.actions.remove(spare)
    assert (tmp_path / "two.fbx").stat().st_size > 0 and fbx_io.export_fbx(tmp_path / "one.fbx") == "numpy curves"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("eld_two_frames_")]  # its temporary file removed


def _parsed_times(path):
    """The animation stack's and the take's times, and each curve's key times by (model, property, axis)."""
    from io_scene_fbx import parse_fbx

    root, _ = parse_fbx.parse(str(path), use_namedtuple=False)
    child = {e[0]: e for e in root[3]}
    by_id = {e[1][0]: e for e in child[b"Objects"][3] if e[1]}
    (stack,) = [e for e in child[b"Objects"][3] if e[0] == b"AnimationStack"]
    stops = {p[1][0]: p[1][4] for e in stack[3] for p in e[3] if p[1][0] in (b"LocalStop", b"ReferenceStop")}
    takes = [tuple(t[1]) for e in child[b"Takes"][3] if e[0] == b"Take" for t in e[3] if t[0].endswith(b"Time")]
    owner = {c[1][1]: (by_id[c[1][2]][1][1], c[1][3]) for c in child[b"Connections"][3]
             if c[1][2] in by_id and by_id[c[1][2]][0] in (b"Model", b"NodeAttribute") and len(c[1]) > 3}  # fmt: skip
    curves = {}
    for c in child[b"Connections"][3]:
        curve = by_id.get(c[1][1])
        if curve is not None and curve[0] == b"AnimationCurve" and c[1][2] in owner:
            times = next(e for e in curve[3] if e[0] == b"KeyTime")[1][0]
            curves[owner[c[1][2]] + (c[1][3],)] = np.asarray(times)
    return stops, takes, curves


def test_the_numpy_file_times_a_take_that_starts_later_as_blenders_bake_does(blender, cmu_dir, tmp_path):
    """Keys from frame 5, and a still camera in the scene (the exporter bakes its lens with the take):
    the stack, the take and every curve timed as Blender's own bake with every key kept times them."""
    obj = _mixamo_scene(cmu_dir, frames=40)
    for fc in fcurves(obj):
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        co[0::2] += 4.0
        fc.keyframe_points.foreach_set("co", co)
        fc.update()
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    assert tuple(obj.animation_data.action.frame_range) == (5.0, 44.0)
    assert addon("fbx_io").export_fbx(tmp_path / "numpy.fbx") == "numpy curves"
    bpy.ops.export_scene.fbx(filepath=str(tmp_path / "baked.fbx"), add_leaf_bones=False, bake_anim_simplify_factor=0.0)
    (our_stops, our_takes, ours), (stops, takes, blenders) = (
        _parsed_times(tmp_path / n) for n in ("numpy.fbx", "baked.fbx")
    )
    assert our_stops == stops and our_takes == takes and stops[b"LocalStop"] == 39 * 46_186_158_000 // 30
    assert ours.keys() == blenders.keys() and any(k[1] == b"FocalLength" for k in ours)
    for key, times in ours.items():  # a held curve keeps its first and last key
        expected = blenders[key] if len(times) == len(blenders[key]) else blenders[key][[0, -1]]
        np.testing.assert_array_equal(times, expected, err_msg=str(key))
