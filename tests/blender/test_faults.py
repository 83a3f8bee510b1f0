"""Repair Faults on a real dance take whose solver spun the right leg (05_16), through the operator
and the batch: no joint faster than a body moves, the faults counted and listed, undone by one undo."""

import gzip
import json
import subprocess
import sys

import bpy
import numpy as np

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.detect import FAULT_SPEED_MPS
from eld_blender.core.jointset import motion_model_positions
from eld_blender.core.normalize import bone_lengths

from .takes import REPO, addon, import_bvh, keys_snapshot, model_positions_in_blender, same_keys

SPUN = "05_16.bvh.gz"  # the right leg spun about the hip at up to 107 m/s, four times


def _top_speed_mps(positions: np.ndarray, fps: float) -> float:
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=-1).max() * fps / 100.0)


def test_a_dance_takes_solver_spins_are_repaired_through_the_operator_and_undone(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / SPUN, tmp_path)
    name = obj.name
    scene = bpy.context.scene
    frames = np.arange(
        scene.frame_start + CMU_LEAD_IN_FRAMES, scene.frame_end + 1
    )  # the T-pose before the motion left out
    before_positions = model_positions_in_blender(obj, frames)
    bpy.ops.ed.undo_push(message="imported")
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True) == {"FINISHED"}
    obj = bpy.data.objects[name]
    after = model_positions_in_blender(obj, frames)
    summary = addon("blender_io").last_summary(obj)
    print(f"{SPUN}: top speed {_top_speed_mps(before_positions, 120.0):.1f} -> {_top_speed_mps(after, 120.0):.1f} m/s, "
          f"{summary['faults_found']}, {summary['fault_frames_repaired']} frames")  # fmt: skip
    assert _top_speed_mps(before_positions, 120.0) > 100.0
    assert _top_speed_mps(after, 120.0) < FAULT_SPEED_MPS
    np.testing.assert_allclose(bone_lengths(after), bone_lengths(before_positions), atol=1e-3)  # a rig stays rigid
    assert summary["faults_found"]["fast"] >= 2 and summary["fault_frames_repaired"] > 40  # out and back: one fault
    assert summary["bones"][0]["fault_frames"] > 0 and summary["bones"][0]["bone"].startswith("r")  # the spun leg first
    assert "faults repaired on" in addon("denoise").summary_line(summary)
    bpy.ops.ed.undo()
    assert same_keys(before, keys_snapshot(bpy.data.objects[name]))


def test_a_clean_take_says_no_faults_were_found(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    summary = addon("blender_io").last_summary(bpy.data.objects[obj.name])
    assert summary["fault_frames_repaired"] == 0 and not any(summary["faults_found"].values())
    assert "no faults found" in addon("denoise").summary_line(summary)


def test_the_batch_repairs_the_spins_and_its_dry_run_lists_them_per_bone(cmu_dir, tmp_path):
    env = {"PYTHONPATH": str(REPO), "BLENDER_USER_RESOURCES": str(tmp_path / "user"), "PATH": "/usr/bin:/bin"}
    take = tmp_path / SPUN.removesuffix(".gz")
    with gzip.open(cmu_dir / SPUN, "rb") as packed:
        take.write_bytes(packed.read())
    runs = {}
    for name, flags in (("dry", ["--dry-run"]), ("run", [])):
        report = tmp_path / f"{name}.json"
        args = [sys.executable, "-m", "eld_blender.batch", str(take), "-o", str(tmp_path / name),
                "--report", str(report), *flags]  # fmt: skip
        done = subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr
        runs[name] = (json.loads(report.read_text()), done.stderr)
    (dry, dry_err), (run, run_err) = runs["dry"], runs["run"]
    shin = dry["files"][0]["joints"]["rShin"]
    assert shin["bone"] == "rShin" and len(shin["faults"]["fast"]) >= 2
    # scene frames: the BVH's first frame (its T-pose) is frame 1, the spin out of the first fault at 05_16's row 192
    assert shin["faults"]["fast"][0][0] <= 1 + CMU_LEAD_IN_FRAMES + 192 <= shin["faults"]["fast"][0][1]
    assert "faults found on" in dry_err and "faults repaired on" in run_err
    assert run["totals"]["faults_found"]["fast"] >= 2 and run["totals"]["fault_frames_repaired"] > 40
    written = read_bvh(tmp_path / "run" / take.name).frames(CMU_LEAD_IN_FRAMES)
    assert _top_speed_mps(motion_model_positions(written), 120.0) < FAULT_SPEED_MPS
