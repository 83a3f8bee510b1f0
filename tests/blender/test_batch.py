"""Batch cleanup of a folder of real takes (BVH, FBX, .blend) plus faulty files, both ways of running it."""

import gzip
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from eld_blender.core.bvh import read_bvh, write_bvh
from eld_blender.core.jointset import motion_model_positions
from eld_blender.core.protocols import PROTOCOLS, rigged_case
from eld_blender.plots import PLANTED

from .takes import BUNDLED, REPO, import_bvh, keys_snapshot

JITTER = next(p for p in PROTOCOLS if p.name == "jitter1cm")

GOOD = {"02_01.bvh", "takes/05_06.bvh", "takes/02_01.fbx", "scenes/02_01.blend"}
CLEAN = {"takes/05_06.bvh"}  # a clean capture with solver spins; the others carry 1 cm of jitter in their rotations
BAD = {"broken.bvh": "BVHError", "takes/no_armature.fbx": "no armature"}


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()
    }


@pytest.fixture(scope="module")
def library(tmp_path_factory, cmu_dir):
    """A small mocap library: real takes as BVH, FBX and .blend (02_01 jittered, 05_06 clean), a
    truncated BVH, an FBX without an armature."""
    root = tmp_path_factory.mktemp("library")
    (root / "takes").mkdir()
    (root / "scenes").mkdir()
    write_bvh(rigged_case(cmu_dir / "02_01.bvh", JITTER).noisy, root / "02_01.bvh")
    import gzip

    with gzip.open(cmu_dir / "05_06.bvh.gz", "rb") as fin:
        (root / "takes" / "05_06.bvh").write_bytes(fin.read())
    text = (cmu_dir / "02_01.bvh").read_text()
    (root / "broken.bvh").write_text(text[: len(text) // 3])  # truncated mid-motion
    bpy.ops.wm.read_factory_settings(use_empty=True)
    import_bvh(root / "02_01.bvh", root)
    bpy.ops.export_scene.fbx(filepath=str(root / "takes" / "02_01.fbx"), bake_anim=True, add_leaf_bones=False)
    bpy.ops.wm.save_as_mainfile(filepath=str(root / "scenes" / "02_01.blend"), copy=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    bpy.ops.export_scene.fbx(filepath=str(root / "takes" / "no_armature.fbx"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return root


def _env(tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO)
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "user")
    return env


def _run(args, tmp_path, extra_env=None):
    env = _env(tmp_path)
    env.update(extra_env or {})
    return subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)


def _module_form(inputs, out, *flags):
    return [sys.executable, "-m", "eld_blender.batch", *map(str, inputs), "-o", str(out), *map(str, flags)]


def _blender_form(inputs, out, *flags):
    """``blender -b --python-exit-code 1 --python eld_blender/batch.py -- ...``: with a real binary when
    one is installed, else the same argv simulated in the bpy module (runpy runs the script file)."""
    argv = ["blender", "-b", "--python-exit-code", "1", "--python", "eld_blender/batch.py", "--",
            *map(str, inputs), "-o", str(out), *map(str, flags)]  # fmt: skip
    if shutil.which("blender"):
        return [shutil.which("blender"), *argv[1:]]
    code = f"import sys, runpy; sys.argv = {argv!r}; runpy.run_path('eld_blender/batch.py', run_name='__main__')"
    return [sys.executable, "-c", code]


def _check_report(report, out):
    by_path = {str(Path(r["path"]).relative_to(report["_root"])): r for r in report["files"]}
    assert set(by_path) == GOOD | set(BAD)
    for name in GOOD:
        record = by_path[name]
        assert record["status"] == "ok", record
        assert record["error"] is None and (out / name).is_file()
        assert record["frames"] > 300 and record["joints_mapped"] == 22 and record["seconds"] > 0
        assert record["fps"] == pytest.approx(120.0, abs=1e-3)
        if name in CLEAN:  # nothing to remove: the motion is kept, and the solver's leg spins repaired
            assert record["jitter_share"] == 0.0 and record["faults_found"]["fast"] >= 1, record
            assert record["fault_frames_repaired"] < 0.3 * record["frames"], record
        else:
            assert record["jitter_share"] == 1.0 and 0.2 < record["mean_correction_cm"] < 5.0, record
        # each foot's planted frames and their skate before and after (CMU takes: feet on the floor)
        assert min(record["foot_contact_frames"].values()) > 0.1 * record["frames"], record["foot_contact_frames"]
        assert record["foot_skate_after_cm"] <= record["foot_skate_before_cm"] + 0.01, record
        for key in ("armatures", "fps", "gaps_filled", "spikes_filled", "max_correction_cm",
                    "bone_length_error_before_cm", "bone_length_error_after_cm"):  # fmt: skip
            assert key in record, key
        if name.endswith(".fbx"):  # the CMU rig's 43 Euler bones too: the curves from numpy, not Blender's bake
            assert record["fbx_written_by"] == "numpy curves", record["fbx_written_by"]
    for name, message in BAD.items():
        record = by_path[name]
        assert record["status"] == "failed" and message in record["error"], record
        assert not (out / name).exists()
    totals = report["totals"]
    assert totals["files"] == 6 and totals["ok"] == 4 and totals["failed"] == 2
    assert not list(out.rglob("*.partial-*"))  # nothing half-written left behind


@pytest.mark.parametrize("form", ["module", "blender"])
def test_batch_cleans_a_library_both_ways_and_never_touches_the_inputs(library, tmp_path, form):
    before = _digest(library)
    out = tmp_path / "out"
    build = _module_form if form == "module" else _blender_form
    run = _run(build([library], out, "--recursive", "--report", tmp_path / "report.json"), tmp_path)
    assert run.returncode == 1, run.stderr[-3000:]  # two files failed
    report = json.loads((tmp_path / "report.json").read_text())
    report["_root"] = str(library)
    _check_report(report, out)
    assert _digest(library) == before  # inputs byte for byte unchanged
    assert "[6/6]" in run.stderr and "left" in run.stderr  # progress per file, with time left
    # The BVH output is the same take, cleaned: same hierarchy and frames, joints moved by ~0.5 cm
    original, cleaned = read_bvh(library / "02_01.bvh"), read_bvh(out / "02_01.bvh")
    assert cleaned.skeleton.joint_names == original.skeleton.joint_names and cleaned.n_frames == original.n_frames
    moved = np.linalg.norm(motion_model_positions(cleaned) - motion_model_positions(original), axis=-1)
    assert 0.1 < moved.mean() < 3.0


def test_the_bvh_batch_output_matches_the_operator_in_blender(library, tmp_path, blender):
    out = tmp_path / "out"
    run = _run(_module_form([library / "02_01.bvh"], out, "--quiet"), tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    obj = import_bvh(library / "02_01.bvh", tmp_path)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    from .takes import model_positions_in_blender

    in_blender = model_positions_in_blender(obj, np.arange(1, read_bvh(out / "02_01.bvh").n_frames + 1))
    from_batch = motion_model_positions(read_bvh(out / "02_01.bvh"))
    assert np.abs(in_blender - from_batch).max() < 1e-3  # cm: the same core path


def test_jobs_two_skip_existing_dry_run_and_a_crashing_worker(library, tmp_path):
    out = tmp_path / "out"
    flags = ["--recursive", "--jobs", "2", "--report", tmp_path / "r.json"]
    run = _run(_module_form([library], out, *flags), tmp_path, {"ELD_BATCH_CRASH_ON": "02_01.fbx"})
    assert run.returncode == 1
    report = json.loads((tmp_path / "r.json").read_text())
    statuses = {Path(r["path"]).name: (r["status"], r["error"]) for r in report["files"]}
    assert statuses["02_01.fbx"][0] == "failed" and "crashed" in statuses["02_01.fbx"][1]  # FBX: a worker's
    assert statuses["02_01.bvh"][0] == statuses["05_06.bvh"][0] == statuses["02_01.blend"][0] == "ok"
    again = _run(_module_form([library], out, *flags, "--skip-existing"), tmp_path)
    report = json.loads((tmp_path / "r.json").read_text())
    statuses = {Path(r["path"]).name: r["status"] for r in report["files"]}
    assert statuses["02_01.fbx"] == "ok"  # resumed: only the missing output is made
    assert [statuses[n] for n in ("02_01.bvh", "05_06.bvh", "02_01.blend")] == ["skipped"] * 3
    assert again.returncode == 1  # the two faulty files still fail

    dry = tmp_path / "dry"
    run = _run(_module_form([library / "02_01.bvh", library / "takes"], dry, "--dry-run", "--report",
                            tmp_path / "d.json"), tmp_path)  # fmt: skip
    report = json.loads((tmp_path / "d.json").read_text())
    assert not dry.exists() or not any(dry.rglob("*"))  # nothing written
    record = next(r for r in report["files"] if r["path"].endswith("02_01.bvh"))
    assert record["status"] == "ok" and set(record["joints"]) == set(__import__("eld_blender.core.jointset",
           fromlist=["MODEL_JOINTS"]).MODEL_JOINTS)  # fmt: skip
    assert all(0.2 < j["jitter_cm"] < 1.5 for name, j in record["joints"].items() if name != "Hips"), record
    assert run.returncode == 1  # no_armature.fbx


def test_bad_usage_exits_with_2(tmp_path):
    assert _run(_module_form([tmp_path / "empty_folder_absent"], tmp_path / "o"), tmp_path).returncode != 0
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _run(_module_form([empty], tmp_path / "o"), tmp_path).returncode == 2  # no motion files
    run = _run([sys.executable, "-m", "eld_blender.batch", str(empty)], tmp_path)  # no -o
    assert run.returncode == 2 and "-o" in run.stderr
    run = _run(_module_form([empty], tmp_path / "o", "--strength", "3"), tmp_path)
    assert run.returncode == 2
    take = tmp_path / "take.bvh"
    take.write_text("")  # never read: the usage error comes before any file (an empty one would fail with 1)
    run = _run(_module_form([take], tmp_path / "o", "--frame-range", "10-5"), tmp_path)
    assert run.returncode == 2 and "ends before it starts" in run.stderr  # before any file is touched
    assert not (tmp_path / "o").exists()


def test_an_unreadable_path_is_reported_and_the_run_goes_on(library, tmp_path):
    run = _run(_module_form([tmp_path / "absent.bvh", library / "02_01.bvh"], tmp_path / "o", "--report",
                            tmp_path / "r.json"), tmp_path)  # fmt: skip
    assert run.returncode == 1
    report = json.loads((tmp_path / "r.json").read_text())
    assert [r["status"] for r in report["files"]] == ["failed", "ok"]
    assert "no such file" in report["files"][0]["error"]


def test_original_action_is_kept_in_a_cleaned_blend(library, tmp_path, blender):
    out = tmp_path / "out"
    assert _run(_module_form([library / "scenes" / "02_01.blend"], out, "--quiet"), tmp_path).returncode == 0
    bpy.ops.wm.open_mainfile(filepath=str(out / "02_01.blend"))
    from .conftest import enable_addon

    enable_addon()
    obj = bpy.data.objects["02_01"]
    assert obj.eld_original_action is not None and obj.eld_original_action.use_fake_user
    assert keys_snapshot(obj)  # the cleaned action is there and has keys


def test_plots_draw_a_before_after_picture_per_file_with_the_overlay_code(library, tmp_path):
    out = tmp_path / "out"
    inputs = [library / "02_01.bvh", library / "takes" / "02_01.fbx"]
    run = _run(_module_form(inputs, out, "--plots", "--quiet"), tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    for picture in (out / "02_01.bvh.png", out / "02_01.fbx.png"):
        assert picture.stat().st_size > 5000, picture
        image = bpy.data.images.load(str(picture))
        width, height = image.size
        pixels = np.array(image.pixels[:]).reshape(height, width, 4)
        bpy.data.images.remove(image)
        ghost = (pixels[..., 0] > 0.8) & (pixels[..., 2] < 0.5)  # the overlay's orange: before
        cleaned = (pixels[..., 2] > 0.6) & (pixels[..., 0] < 0.4)  # blue: after
        # a clean take changes little, so the cleaned curve covers most of the original: both are
        # there in thousands of pixels, not in a few stray ones
        assert ghost.sum() > 1000 and cleaned.sum() > 2000, (ghost.sum(), cleaned.sum())
        assert (width, height) == (1000, 7 * 180)  # three joints, and a height and a slide band per foot
        planted = np.all(np.abs(pixels[..., :3] - np.array(PLANTED[:3])) < 0.02, axis=-1)
        feet = planted[: 4 * 180]  # the feet's bands, at the bottom of the image (its rows start there)
        assert feet.mean() > 0.2 and not planted[4 * 180 :].any(), (feet.mean(), planted[4 * 180 :].sum())


def test_an_output_folder_that_would_overwrite_inputs_is_refused(library, tmp_path):
    copy = tmp_path / "lib"
    shutil.copytree(library, copy)
    before = _digest(copy)
    run = _run(_module_form([copy], copy, "--recursive"), tmp_path)
    assert run.returncode == 2 and "would overwrite the input" in run.stderr
    assert _digest(copy) == before


def test_an_output_folder_inside_the_input_folder_is_left_out_of_the_inputs_and_the_run_resumes(tmp_path):
    copy = tmp_path / "lib"
    (copy / "sub").mkdir(parents=True)
    with gzip.open(BUNDLED / "09_06.bvh.gz", "rb") as fin:
        (copy / "sub" / "09_06.bvh").write_bytes(fin.read())
    out = copy / "cleaned"
    for flags in ((), ("--skip-existing",)):  # a second run sees its own outputs as outputs, not inputs
        run = _run(_module_form([copy], out, "--recursive", "--report", tmp_path / "r.json", *flags), tmp_path)
        assert run.returncode == 0, run.stderr[-3000:]
        report = json.loads((tmp_path / "r.json").read_text())
        assert [Path(r["path"]).relative_to(copy).as_posix() for r in report["files"]] == ["sub/09_06.bvh"]
    assert report["files"][0]["status"] == "skipped" and (out / "sub" / "09_06.bvh").is_file()


def test_a_take_with_namespaced_joint_names_is_written_back_readable_by_both_readers(cmu_dir, tmp_path, blender):
    import dataclasses

    from eld_blender.core.bvh import write_bvh
    from eld_blender.core.skeleton import motion_positions

    motion = rigged_case(cmu_dir / "02_01.bvh", JITTER).noisy  # jittered: there is something to clean
    skeleton = motion.skeleton
    renamed = dataclasses.replace(
        motion,
        skeleton=dataclasses.replace(
            skeleton,
            joint_names=tuple("mixamorig:" + n for n in skeleton.joint_names),
            channel_names=tuple("mixamorig:" + label for label in skeleton.channel_names),
        ),
    )
    source = tmp_path / "in" / "namespaced.bvh"
    source.parent.mkdir()
    write_bvh(renamed, source)
    out = tmp_path / "out"
    run = _run(_module_form([source], out, "--quiet"), tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    cleaned = read_bvh(out / "namespaced.bvh")  # our reader
    assert cleaned.skeleton.channel_names == renamed.skeleton.channel_names
    moved = np.linalg.norm(motion_positions(cleaned) - motion_positions(motion), axis=-1)
    assert 0.05 < moved.mean() < 3.0  # cleaned, not copied
    obj = import_bvh(out / "namespaced.bvh", tmp_path)  # Blender's importer
    assert len(obj.pose.bones) == len(skeleton.joint_names)
    assert all(b.name.startswith("mixamorig:") for b in obj.pose.bones)
    assert len(keys_snapshot(obj)) == 3 * len(obj.pose.bones) + 3


def test_a_report_path_that_cannot_be_written_is_a_usage_error_before_any_work(library, tmp_path):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    for report, why in ((folder, "it is a folder"), (a_file / "sub" / "r.json", "a_file is a file, not a folder")):
        out = tmp_path / "out"
        run = _run(_module_form([library / "02_01.bvh"], out, "--report", report), tmp_path)
        assert run.returncode == 2 and "cannot write the report" in run.stderr and why in run.stderr, run.stderr
        assert not out.exists()  # refused before any file was cleaned
    report = tmp_path / "deep" / "r.json"
    run = _run(_module_form([library / "02_01.bvh"], tmp_path / "out", "--report", report, "--quiet"), tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    json.loads(report.read_text(), parse_constant=lambda c: pytest.fail(f"{c} is not strict JSON"))
    assert not [p for p in report.parent.iterdir() if p.name.startswith(".")]  # no probe or partial left


def test_a_sample_of_the_fuzz_corpus_through_the_batch_reports_every_file_and_leaves_nothing_behind(tmp_path):
    from ..core.test_bvh_fuzz import _mutate

    with gzip.open(BUNDLED / "09_06.bvh.gz", "rt") as handle:
        text = handle.read()
    rng = np.random.default_rng(7)
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    (corpus / "clean.bvh").write_text(text)
    for case in range(16):
        (corpus / f"mutant_{case:02d}.bvh").write_bytes(_mutate(text, rng))
    before = _digest(corpus)
    out, report_path = tmp_path / "out", tmp_path / "report.json"
    run = _run(_module_form([corpus], out, "--report", report_path, "--jobs", "2", "--quiet"), tmp_path)
    report = json.loads(report_path.read_text(), parse_constant=lambda c: pytest.fail(f"{c} is not strict JSON"))
    statuses = {Path(r["path"]).name: r["status"] for r in report["files"]}
    assert len(statuses) == 17 and statuses["clean.bvh"] == "ok" and set(statuses.values()) <= {"ok", "failed"}
    failed = [r for r in report["files"] if r["status"] == "failed"]
    assert run.returncode == (1 if failed else 0), run.stderr[-3000:]
    assert failed, "a corpus this broken has files the batch must refuse"
    for record in failed:  # short messages that name the file; no output for a failed file
        assert len(record["error"]) <= 300 and Path(record["path"]).name in record["error"], record["error"]
        assert not (out / Path(record["path"]).name).exists()
    for record in report["files"]:
        if record["status"] == "ok":
            assert read_bvh(out / Path(record["path"]).name).n_frames == record["frames"]
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no temporary file left
    assert _digest(corpus) == before
