"""`make demo`: a noisy bundled CMU take, cleaned headless with the shipped model, written out
with a before/after picture.

Steps: read the bundled take (02_01, walking, held-out subject 02), corrupt its joints with 1 cm
Gaussian jitter and a 60-frame left-knee gap in every 120 frames (seeded), solve that into a noisy
BVH take of its own and write it; then clean it as the add-on does (joint positions -> windowed
ELD inference with onnxruntime -> rest bone lengths -> rotations solved back from the original
pose), write the cleaned BVH, re-import it with Blender's own BVH importer (headless bpy) and
measure it against the clean take. (The add-on's operator, issue 6, will run this on an armature
in place; until then the demo drives the same core and inference code directly.)
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from eld_blender.core.bvh import read_bvh, write_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.corruption import add_jitter_cm, gap_mask
from eld_blender.core.geometry import motion_from_pose, solve_pose
from eld_blender.core.jointset import (
    CMU_BVH_JOINT_MAP,
    LEFT_KNEE,
    MODEL_JOINTS,
    rest_model_positions,
    skeleton_model_positions,
)
from eld_blender.core.metrics import accel_error, ble_cm, masked_rmse_cm, rmse_cm
from eld_blender.core.normalize import rest_bone_lengths
from eld_blender.core.skeleton import Motion, local_transforms
from eld_blender.inference import load_model

REPO = Path(__file__).resolve().parents[1]
BUNDLED_TAKE = REPO / "tests" / "data" / "02_01.bvh.gz"
OUT = REPO / "out"


def take_positions(motion: Motion) -> np.ndarray:
    translations, rotations = local_transforms(motion)
    return skeleton_model_positions(motion.skeleton, rotations, translations, CMU_BVH_JOINT_MAP)


def clean(noisy: Motion, missing: np.ndarray, rest_lengths: np.ndarray, model_name: str = "eld") -> Motion:
    """The add-on's cleanup on a take: positions, model, bone lengths, rotations."""
    translations, rotations = local_transforms(noisy)
    positions = skeleton_model_positions(noisy.skeleton, rotations, translations, CMU_BVH_JOINT_MAP)
    denoiser = load_model(model_name)
    cleaned = denoiser.denoise(positions, missing, rest_lengths, enforce_bone_lengths=True)
    resolved = CMU_BVH_JOINT_MAP.resolve(noisy.skeleton.joint_names)
    new_rot, new_trans = solve_pose(noisy.skeleton, rotations, translations, cleaned, resolved)
    return motion_from_pose(noisy, new_rot, new_trans)


def blender_joint_positions(path: Path, n_frames: int) -> np.ndarray:
    """Import a BVH with Blender's own importer, headless, and read its joints per frame (cm, BVH axes)."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="eld_demo_user_"))
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=True)
    armature = bpy.context.object
    heads, tails = [], []
    for frame in range(n_frames):
        bpy.context.scene.frame_set(bpy.context.scene.frame_start + frame)
        heads.append([tuple(b.head) for b in armature.pose.bones])
        tails.append([tuple(b.tail) for b in armature.pose.bones])
    to_bvh = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # Blender Z up -> BVH Y up
    names = [b.name for b in armature.pose.bones]
    resolved = CMU_BVH_JOINT_MAP.resolve(names)
    return resolved.gather(np.array(heads) @ to_bvh.T, np.array(tails) @ to_bvh.T)


def picture(truth, noisy, cleaned, missing, fps, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(len(truth)) / fps
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), constrained_layout=True)
    gaps = missing[:, LEFT_KNEE]
    for ax, joint, title in ((axes[0], "lHand", "Left wrist height"), (axes[1], "lShin", "Left knee height")):
        j = MODEL_JOINTS.index(joint)
        ax.plot(t, noisy[:, j, 1], color="tab:red", lw=0.8, alpha=0.8, label="noisy input")
        ax.plot(t, truth[:, j, 1], color="black", lw=1.0, ls="--", label="clean take")
        ax.plot(t, cleaned[:, j, 1], color="tab:blue", lw=1.4, label="cleaned")
        ax.fill_between(
            t,
            0,
            1,
            where=gaps,
            color="tab:orange",
            alpha=0.15,
            transform=ax.get_xaxis_transform(),
            label="knee missing",
        )
        ax.set(title=f"{title}, 02_01 walk", xlabel="time (s)", ylabel="height (cm)")
        ax.legend(loc="upper right", ncol=4, fontsize=8)
    ax = axes[2]
    per_frame = lambda x: np.sqrt(np.mean((x - truth) ** 2, axis=(1, 2)))  # noqa: E731
    ax.plot(t, per_frame(noisy), color="tab:red", lw=0.8, label="noisy input")
    ax.plot(t, per_frame(cleaned), color="tab:blue", lw=1.4, label="cleaned")
    ax.set(title="RMSE per frame against the clean take", xlabel="time (s)", ylabel="RMSE (cm)")
    ax.legend(loc="upper right")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> int:
    OUT.mkdir(exist_ok=True)
    clean_take = read_bvh(BUNDLED_TAKE).frames(CMU_LEAD_IN_FRAMES)
    truth = take_positions(clean_take)
    rest_lengths = rest_bone_lengths(rest_model_positions(clean_take.skeleton, CMU_BVH_JOINT_MAP))

    # The noisy take: the clean take's joints jittered by 1 cm, and the left knee lost for 60 frames
    # of every 120, held at its last seen place as a solver does when a marker drops out; solved
    # into a BVH take of its own. The cleanup is told which frames the knee was lost in.
    rng = np.random.default_rng(2024)
    jittered = add_jitter_cm(truth, 1.0, rng)
    missing = gap_mask(len(truth), len(MODEL_JOINTS), LEFT_KNEE, 60, rng)
    seen = np.where(~missing[:, LEFT_KNEE], np.arange(len(truth)), 0)
    jittered[:, LEFT_KNEE] = jittered[np.maximum.accumulate(seen), LEFT_KNEE]
    translations, rotations = local_transforms(clean_take)
    resolved = CMU_BVH_JOINT_MAP.resolve(clean_take.skeleton.joint_names)
    noisy_take = motion_from_pose(
        clean_take, *solve_pose(clean_take.skeleton, rotations, translations, jittered, resolved)
    )
    write_bvh(noisy_take, OUT / "02_01_noisy.bvh")

    cleaned_take = clean(read_bvh(OUT / "02_01_noisy.bvh"), missing, rest_lengths)
    write_bvh(cleaned_take, OUT / "02_01_cleaned.bvh")

    noisy = take_positions(noisy_take)
    in_blender = blender_joint_positions(OUT / "02_01_cleaned.bvh", clean_take.n_frames)
    picture(truth, noisy, in_blender, missing, clean_take.fps, OUT / "02_01_before_after.png")

    fps = clean_take.fps
    print(f"take: {BUNDLED_TAKE.name}, {clean_take.n_frames} frames at {fps:.0f} fps, {len(MODEL_JOINTS)} joints")
    denoiser = load_model("eld")
    print(f"model: {denoiser.name} {denoiser.version} ({denoiser.path})")
    print(f"{'':12s} {'RMSE cm':>8s} {'knee gap RMSE cm':>17s} {'BLE cm':>8s} {'accel m/s2':>11s}")
    for label, pos in (("noisy", noisy), ("cleaned", in_blender)):
        print(
            f"{label:12s} {rmse_cm(pos, truth):8.3f} {masked_rmse_cm(pos, truth, missing):17.3f} "
            f"{ble_cm(pos, truth):8.3f} {accel_error(pos, truth, fps):11.1f}"
        )
    print(f"wrote {OUT / '02_01_noisy.bvh'}, {OUT / '02_01_cleaned.bvh'}, {OUT / '02_01_before_after.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
