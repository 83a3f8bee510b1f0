"""`make demo`: the main job on the bundled default take, headless.

1. The bundled take (02_01, walking, held-out subject 02) loses its lead-in frames; its joints get
   1 cm of seeded Gaussian jitter, solved into a noisy BVH take of the same skeleton
   (``out/02_01_noisy.bvh``).
2. Blender's own BVH importer reads it (headless bpy). The left knee's marker is lost for 60
   frames in every 120, as a solver leaves it: the thigh's rotation keys are gone there.
3. The add-on's operator, "Denoise Selected Action", cleans the armature in place with the shipped
   model (one undoable step), and Blender's own BVH exporter writes ``out/02_01_cleaned.bvh``.
4. The RMSE against the clean take is printed (from Blender's evaluated pose, and again from the
   exported file read back), and ``out/02_01_before_after.png`` shows before/after F-curves and
   joint trajectories.
5. The same take at 30 fps (every fourth frame, as a 30 fps capture samples it, with its own 1 cm
   of jitter): the operator cleans it at the scene's rate, and the clean take at 30 fps, with
   nothing to remove, is left as it was.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from eld_blender.core.bvh import read_bvh, write_bvh
from eld_blender.core.cleanup import Z_UP_TO_Y_UP
from eld_blender.core.corruption import gap_mask
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP, LEFT_KNEE, MODEL_JOINTS, motion_model_positions
from eld_blender.core.metrics import accel_error, ble_cm, masked_rmse_cm, rmse_cm
from eld_blender.core.protocols import PROTOCOLS, rigged_case
from tools.dev_extension import ADDON_MODULE as ADDON
from tools.dev_extension import install_development_extension

REPO = Path(__file__).resolve().parents[1]
BUNDLED_TAKE = REPO / "tests" / "data" / "02_01.bvh.gz"
OUT = REPO / "out"
JITTER = next(p for p in PROTOCOLS if p.name == "jitter1cm")
SEED = 2024
THIGH_PATH = 'pose.bones["lThigh"].rotation_euler'


def start_blender():
    """Headless bpy with a throwaway user folder and the add-on as a development extension."""
    user = Path(tempfile.mkdtemp(prefix="eld_demo_user_"))
    os.environ["BLENDER_USER_RESOURCES"] = str(user)
    install_development_extension(user)
    import bpy

    # isort: split
    import addon_utils  # Blender's own module, importable once bpy is

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(ADDON, default_set=True)
    return bpy, user


def curve_values(bpy, obj, data_path: str, index: int, frames: np.ndarray) -> np.ndarray:
    from bl_ext.user_default.eld_blender.blender_io import action_fcurves

    fc = next(f for f in action_fcurves(obj) if f.data_path == data_path and f.array_index == index)
    return np.array([fc.evaluate(float(f)) for f in frames])


def joint_positions(bpy, obj, frames) -> np.ndarray:
    from bl_ext.user_default.eld_blender.blender_io import evaluated_model_joints

    return evaluated_model_joints(obj, frames, CMU_BVH_JOINT_MAP) @ Z_UP_TO_Y_UP.T


def picture(truth, noisy, cleaned, curves, gaps, fps, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(truth)) / fps
    fig, axes = plt.subplots(4, 1, figsize=(10, 12), constrained_layout=True)

    def shade(ax):
        ax.fill_between(t, 0, 1, where=gaps, color="tab:orange", alpha=0.15, transform=ax.get_xaxis_transform(),
                        label="knee lost (no thigh keys)")  # fmt: skip

    ax = axes[0]
    ax.plot(t, curves["noisy"], color="tab:red", lw=0.8, label="noisy keys (gaps interpolated by Blender)")
    ax.plot(t, curves["clean"], color="black", lw=1.0, ls="--", label="clean take")
    ax.plot(t, curves["cleaned"], color="tab:blue", lw=1.4, label="cleaned keys")
    shade(ax)
    ax.set(title="F-curve: lThigh rotation X (the gaps' bone)", xlabel="time (s)", ylabel="degrees")
    ax.legend(loc="upper right", fontsize=8)
    for ax, joint, title in ((axes[1], "lShin", "Left knee height"), (axes[2], "lHand", "Left wrist height")):
        j = MODEL_JOINTS.index(joint)
        ax.plot(t, noisy[:, j, 1], color="tab:red", lw=0.8, alpha=0.8, label="noisy")
        ax.plot(t, truth[:, j, 1], color="black", lw=1.0, ls="--", label="clean take")
        ax.plot(t, cleaned[:, j, 1], color="tab:blue", lw=1.4, label="cleaned")
        shade(ax)
        ax.set(title=f"{title}, 02_01 walk", xlabel="time (s)", ylabel="height (cm)")
        ax.legend(loc="upper right", ncol=4, fontsize=8)
    ax = axes[3]
    per_frame = lambda x: np.sqrt(np.mean((x - truth) ** 2, axis=(1, 2)))  # noqa: E731
    ax.plot(t, per_frame(noisy), color="tab:red", lw=0.8, label="noisy")
    ax.plot(t, per_frame(cleaned), color="tab:blue", lw=1.4, label="cleaned")
    shade(ax)
    ax.set(title="RMSE per frame against the clean take", xlabel="time (s)", ylabel="RMSE (cm)")
    ax.legend(loc="upper right")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def denoise_imported(bpy, path: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """Import a BVH (the scene takes its rate), run the operator: (joints before, after, summary)."""
    bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=True, update_scene_duration=True)
    obj = bpy.context.object
    frames = np.arange(1, read_bvh(path).n_frames + 1)
    before = joint_positions(bpy, obj, frames)
    if bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True) != {"FINISHED"}:
        raise RuntimeError(f"denoise failed on {path.name}")
    return before, joint_positions(bpy, obj, frames), json.loads(obj.eld_last_summary)


def at_30_fps(bpy, plain: Path) -> dict:
    """The same take at 30 fps: noisy and cleaned RMSE, and how much the clean take changes."""
    case = rigged_case(plain, JITTER, seed=SEED, fps=30.0)
    noisy_path, clean_path = OUT / "02_01_30fps_noisy.bvh", OUT / "02_01_30fps_clean.bvh"
    write_bvh(case.noisy, noisy_path)
    write_bvh(case.clean, clean_path)
    noisy, cleaned, summary = denoise_imported(bpy, noisy_path)
    clean_before, clean_after, clean_summary = denoise_imported(bpy, clean_path)
    return dict(
        frames=len(noisy),
        fps=summary["fps"],
        noisy=rmse_cm(noisy, case.truth),
        cleaned=rmse_cm(cleaned, case.truth),
        accel=(accel_error(noisy, case.truth, 30.0), accel_error(cleaned, case.truth, 30.0)),
        clean_change=rmse_cm(clean_after, clean_before),
        clean_jitter=clean_summary["jitter_cm"],
        seconds=summary["seconds"],
    )


def main() -> int:
    OUT.mkdir(exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="eld_demo_"))
    plain = work / "02_01.bvh"
    with gzip.open(BUNDLED_TAKE, "rb") as fin, open(plain, "wb") as fout:
        shutil.copyfileobj(fin, fout)
    case = rigged_case(plain, JITTER, seed=SEED)  # jittered joints solved into the rig
    noisy_path = OUT / "02_01_noisy.bvh"
    write_bvh(case.noisy, noisy_path)
    n_frames, fps = case.noisy.n_frames, case.noisy.fps

    bpy, user = start_blender()
    try:
        bpy.ops.import_anim.bvh(filepath=str(noisy_path), update_scene_fps=True, update_scene_duration=True)
        obj = bpy.context.object
        frames = np.arange(1, n_frames + 1)  # the importer puts file frame 0 on frame 1
        gaps = gap_mask(n_frames, len(MODEL_JOINTS), LEFT_KNEE, 60, np.random.default_rng(SEED))[:, LEFT_KNEE]
        from bl_ext.user_default.eld_blender.blender_io import action_fcurves

        for fc in action_fcurves(obj):  # the knee's marker lost: no thigh rotation keys in the gaps
            if fc.data_path == THIGH_PATH:
                lost = set(frames[gaps].tolist())
                for key in [k for k in fc.keyframe_points if int(round(k.co[0])) in lost][::-1]:
                    fc.keyframe_points.remove(key)
        noisy = joint_positions(bpy, obj, frames)
        noisy_curve = np.rad2deg(curve_values(bpy, obj, THIGH_PATH, 0, frames))

        bpy.ops.ed.undo_push(message="imported")
        result = bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True)  # the operator, as one undo step
        if result != {"FINISHED"}:
            print(f"denoise failed: {result}", file=sys.stderr)
            return 1
        summary = json.loads(obj.eld_last_summary)
        cleaned = joint_positions(bpy, obj, frames)
        cleaned_curve = np.rad2deg(curve_values(bpy, obj, THIGH_PATH, 0, frames))
        cleaned_path = OUT / "02_01_cleaned.bvh"
        bpy.ops.export_anim.bvh(filepath=str(cleaned_path), frame_start=1, frame_end=n_frames)
        slow = at_30_fps(bpy, plain)
    finally:
        shutil.rmtree(user, ignore_errors=True)

    exported = motion_model_positions(read_bvh(cleaned_path)) @ Z_UP_TO_Y_UP.T  # Blender's exporter writes Z up
    skel = case.clean.skeleton
    thigh_x = skel.rotation_channels[skel.index("lThigh")][0]
    clean_curve = case.clean.channels[:, thigh_x]
    lost = np.zeros((n_frames, len(MODEL_JOINTS)), bool)
    lost[np.ix_(gaps, [MODEL_JOINTS.index(j) for j in ("lShin", "lFoot", "lFoot_end")])] = True
    truth = case.truth
    curves = {"noisy": noisy_curve, "cleaned": cleaned_curve, "clean": clean_curve}
    picture(truth, noisy, cleaned, curves, gaps, fps, OUT / "02_01_before_after.png")

    print(f"take: {BUNDLED_TAKE.name}, {n_frames} frames at {fps:.0f} fps, {len(MODEL_JOINTS)} model joints")
    print(f"corruption: 1 cm jitter (seed {SEED}); left knee lost 60 of every 120 frames (thigh keys removed)")
    print(f"model: {summary['model']}, read path: {summary['read_path']}, {summary['seconds']:.2f} s in the operator")
    print(f"{'':24s} {'RMSE cm':>8s} {'lost-leg RMSE cm':>17s} {'BLE cm':>7s} {'accel m/s2':>11s}")
    for label, pos in (("noisy", noisy), ("cleaned (Blender pose)", cleaned), ("cleaned (exported BVH)", exported)):
        print(
            f"{label:24s} {rmse_cm(pos, truth):8.3f} {masked_rmse_cm(pos, truth, lost):17.3f} "
            f"{ble_cm(pos, truth):7.3f} {accel_error(pos, truth, fps):11.1f}"
        )
    print(
        f"the same take at {slow['fps']:.0f} fps ({slow['frames']} frames, 1 cm jitter, {slow['seconds']:.2f} s): "
        f"RMSE noisy {slow['noisy']:.3f} -> cleaned {slow['cleaned']:.3f} cm, "
        f"accel {slow['accel'][0]:.1f} -> {slow['accel'][1]:.1f} m/s2"
    )
    print(
        f"the clean take at {slow['fps']:.0f} fps (jitter estimated {slow['clean_jitter']:.3f} cm): "
        f"changed by {slow['clean_change']:.4f} cm RMS (nothing to remove, motion kept)"
    )
    print(f"wrote {noisy_path}, {cleaned_path}, {OUT / '02_01_before_after.png'}, and the 30 fps takes beside")
    return 0


if __name__ == "__main__":
    sys.exit(main())
