"""Takes at the rates users bring (24 and 30 fps beside 120), through the operator and the batch."""

import json
import os
import subprocess
import sys

import bpy
import numpy as np
import pytest

from eld_blender.core.bvh import read_bvh, write_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.jointset import motion_model_positions
from eld_blender.core.metrics import rmse_cm
from eld_blender.core.protocols import PROTOCOLS, clean_rigged, motion_at_rate, rigged_case
from eld_blender.inference import load_model

from .takes import REPO, fcurves, import_bvh, import_motion, keys_snapshot, model_positions_in_blender, same_keys

JITTER = next(p for p in PROTOCOLS if p.name == "jitter1cm")
TAKE = "02_05.bvh.gz"  # boxing: the fastest motion of the test subjects, 371 frames at 24 fps


def _summary(obj) -> dict:
    return json.loads(obj.eld_last_summary)


@pytest.mark.parametrize("fps", [24, 30])
def test_a_jittered_take_at_a_low_rate_is_cleaned_at_its_rate(blender, cmu_dir, tmp_path, fps):
    """Blender's BVH importer sets the scene's rate; the operator cleans at it, as evaluate.py does."""
    case = rigged_case(cmu_dir / TAKE, JITTER, fps=fps)
    obj = import_motion(case.noisy, tmp_path, "noisy")
    scene = bpy.context.scene
    assert scene.render.fps / scene.render.fps_base == pytest.approx(fps)
    frames = np.arange(1, case.noisy.n_frames + 1)
    noisy = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    cleaned = model_positions_in_blender(obj, frames)
    expected = clean_rigged(case, load_model("eld"))
    ours, theirs, before = rmse_cm(cleaned, case.truth), rmse_cm(expected, case.truth), rmse_cm(noisy, case.truth)
    print(f"{fps} fps: noisy {before:.3f} cm, operator {ours:.3f} cm, evaluate {theirs:.3f} cm")
    assert ours < 0.7 * before  # measured: 0.66x at 24 fps, 0.61x at 30 (the model without the rate: 1.4x, 1.0x)
    assert abs(ours - theirs) <= 0.01 * theirs
    summary = _summary(obj)
    assert summary["fps"] == pytest.approx(fps) and summary["jitter_share"] == 1.0
    # the summary counts the planted frames of each foot (a boxer punching in place: nearly all) and their skate
    feet = summary["foot_contact_frames"]
    assert all(0.9 * len(frames) < feet[foot] <= len(frames) for foot in ("left", "right")), feet
    assert summary["foot_skate_after_cm"] < summary["foot_skate_before_cm"]
    assert f"feet planted on {feet['left']} and {feet['right']} frames" in addon_summary_line(obj)


@pytest.mark.parametrize("fps", [24, 30, 120])
def test_a_clean_take_is_left_as_it_was_and_a_cleaned_one_is_not_cleaned_again(blender, cmu_dir, tmp_path, fps):
    """Do no harm: a clean capture changes by at most 0.05 cm RMS, and so does cleaning a cleaned take."""
    clean = motion_at_rate(read_bvh(cmu_dir / TAKE).frames(CMU_LEAD_IN_FRAMES), fps)
    obj = import_motion(clean, tmp_path, "clean")
    frames = np.arange(1, clean.n_frames + 1)
    before = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    change = rmse_cm(model_positions_in_blender(obj, frames), before)
    assert change <= 0.05 and _summary(obj)["jitter_share"] == 0.0, change
    assert "nothing the model would remove" in addon_summary_line(obj)

    case = rigged_case(cmu_dir / TAKE, JITTER, fps=fps)
    noisy = import_motion(case.noisy, tmp_path, "noisy")
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    once = model_positions_in_blender(noisy, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    again = rmse_cm(model_positions_in_blender(noisy, frames), once)
    print(f"{fps} fps: clean take changed {change:.4f} cm, cleaned take again {again:.4f} cm")
    assert again <= 0.05


def addon_summary_line(obj) -> str:
    from .takes import addon

    summary = _summary(obj)
    summary.setdefault("seconds", 0.0)
    return addon("denoise").summary_line(summary)


def test_a_take_scaled_to_the_scenes_rate_on_import_is_cleaned_on_its_own_keys_at_its_rate(blender, cmu_dir, tmp_path):
    """A 30 fps BVH imported into a 24 fps scene with the importer's time scaling has keys every
    0.8 frames: it is cleaned at 30 fps on those keys (none added, none moved in time), on the fast path."""
    case = rigged_case(cmu_dir / TAKE, JITTER, fps=30)
    path = tmp_path / "at30.bvh"
    write_bvh(case.noisy, path)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 24, 1.0
    bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=False, use_fps_scale=True)
    obj = bpy.context.object
    frames = 1.0 + 0.8 * np.arange(case.noisy.n_frames)
    before = keys_snapshot(obj)
    noisy = model_positions_in_blender(obj, frames)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    summary = _summary(obj)
    assert summary["fps"] == pytest.approx(30.0, abs=1e-3) and summary["frame_step"] == pytest.approx(0.8, abs=1e-5)
    assert summary["read_path"] == "fast" and summary["frames"] == case.noisy.n_frames
    after = keys_snapshot(obj)
    for key, (co, *_rest) in before.items():
        np.testing.assert_array_equal(after[key][0].reshape(-1, 2)[:, 0], co.reshape(-1, 2)[:, 0])  # key times kept
    cleaned = model_positions_in_blender(obj, frames)
    expected = clean_rigged(case, load_model("eld"))
    ours, theirs, before_rmse = rmse_cm(cleaned, case.truth), rmse_cm(expected, case.truth), rmse_cm(noisy, case.truth)
    print(f"30 fps scaled into 24: noisy {before_rmse:.3f} cm, operator {ours:.3f} cm, evaluate {theirs:.3f} cm")
    assert ours < 0.7 * before_rmse and abs(ours - theirs) <= 0.01 * theirs


def test_keys_between_frames_on_no_common_spacing_are_refused_and_left_as_they_were(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    curve = next(fc for fc in fcurves(obj) if fc.data_path.endswith('"lThigh"].rotation_euler'))
    for key in list(curve.keyframe_points)[10:14]:
        key.co.x += 0.3
    before = keys_snapshot(obj)
    with pytest.raises(RuntimeError, match=r"keys of 'lThigh' lie between frames .*on no common spacing"):
        bpy.ops.anim.eld_denoise("EXEC_DEFAULT")
    assert same_keys(before, keys_snapshot(obj)) and obj.eld_last_summary == ""


@pytest.mark.parametrize("fps, base", [(12, 1.0), (300, 1.0), (24, 2.0)])
def test_a_scene_rate_outside_the_supported_range_is_refused(blender, cmu_dir, tmp_path, fps, base):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = fps, base
    before = keys_snapshot(obj)
    with pytest.raises(RuntimeError, match="supports 23.976 to 240 fps"):
        bpy.ops.anim.eld_denoise("EXEC_DEFAULT")
    assert same_keys(before, keys_snapshot(obj)) and obj.eld_last_summary == ""


@pytest.mark.parametrize("fps", [24, 30])
def test_the_batch_cleans_a_low_rate_bvh_at_its_frame_time_and_reports_the_rate(cmu_dir, tmp_path, fps):
    case = rigged_case(cmu_dir / TAKE, JITTER, fps=fps)
    source = tmp_path / f"boxing_{fps}.bvh"
    write_bvh(case.noisy, source)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    report = tmp_path / "report.json"
    run = subprocess.run(
        [sys.executable, "-m", "eld_blender.batch", str(source), "-o", str(tmp_path / "out"), "--report", str(report)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    record = json.loads(report.read_text())["files"][0]
    assert record["fps"] == pytest.approx(fps) and record["jitter_share"] == 1.0
    cleaned = motion_model_positions(read_bvh(tmp_path / "out" / source.name))
    expected = clean_rigged(case, load_model("eld"))
    noisy = motion_model_positions(case.noisy)
    assert rmse_cm(cleaned, case.truth) < 0.7 * rmse_cm(noisy, case.truth)
    assert np.abs(cleaned - expected).max() < 0.01  # cm: the same core path as the evaluation
