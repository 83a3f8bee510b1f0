"""Speed of the pure-numpy core on a 10,000-frame take of the data's 43-joint skeleton.

Prints each stage's time (read, forward kinematics, bone-length projection, pose solve, windowing)
and, in the same run, a per-frame Python reference of forward kinematics on the same take, with the
ratio. Last line: one JSON object.

    .venv/bin/python -m benchmarks.core_speed
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from eld_blender.core.bvh import read_bvh
from eld_blender.core.geometry import project_bone_lengths, solve_pose
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP, skeleton_model_positions
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.skeleton import Motion, forward_kinematics, local_transforms
from eld_blender.core.windowing import blend_windows, split_windows

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"
TAKES = ["14_12.bvh.gz", "14_30.bvh.gz", "14_29.bvh.gz", "02_10.bvh.gz", "14_17.bvh.gz"]
FRAMES = 10_000


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return min(times), result


def per_frame_fk(skeleton, rotations, translations):
    """The plain way: one frame at a time, one 4x4 matrix chain per joint."""
    out = np.empty(rotations.shape[:2] + (3,))
    for f in range(len(rotations)):
        world = []
        for j in range(skeleton.n_joints):
            m = np.eye(4)
            m[:3, :3] = skeleton.rest_rotations[j] @ rotations[f, j]
            m[:3, 3] = skeleton.offsets[j] + skeleton.rest_rotations[j] @ translations[f, j]
            world.append(m if skeleton.parents[j] < 0 else world[skeleton.parents[j]] @ m)
            out[f, j] = world[-1][:3, 3]
    return out


def main() -> None:
    read_s, motions = best_of(lambda: [read_bvh(DATA / t) for t in TAKES], repeat=1)
    channels = np.concatenate([m.channels[8:] for m in motions])[:FRAMES]
    motion = Motion(motions[0].skeleton, channels, motions[0].frame_time_s)
    skel = motion.skeleton
    t, r = local_transforms(motion)
    fk_s, (positions, _) = best_of(lambda: forward_kinematics(skel, r, t))
    truth = skeleton_model_positions(skel, r, t, CMU_BVH_JOINT_MAP)
    noisy = truth + np.random.default_rng(0).normal(0, 0.5, truth.shape)
    rest = bone_lengths(truth[:1])[0]
    project_s, projected = best_of(lambda: project_bone_lengths(noisy, rest))
    resolved = CMU_BVH_JOINT_MAP.resolve(skel.joint_names)
    solve_s, _ = best_of(lambda: solve_pose(skel, r, t, projected, resolved))
    window_s, _ = best_of(lambda: blend_windows(split_windows(noisy.reshape(FRAMES, -1), 120, 60), FRAMES, 60))
    ref_frames = 500
    ref_s, ref = best_of(lambda: per_frame_fk(skel, r[:ref_frames], t[:ref_frames]), repeat=1)
    np.testing.assert_allclose(ref, positions[:ref_frames], atol=1e-9)
    ref_full_s = ref_s * FRAMES / ref_frames
    print(f"take: {FRAMES} frames, {skel.n_joints} joints (5 CMU takes joined)")
    for name, value in (
        ("read (5 files)", read_s),
        ("forward kinematics", fk_s),
        ("bone-length projection", project_s),
        ("pose solve", solve_s),
        ("window split + blend", window_s),
    ):
        print(f"  {name:24s} {value * 1000:8.1f} ms")
    print(f"  per-frame FK reference  {ref_full_s * 1000:8.1f} ms (measured on {ref_frames} frames, scaled)")
    print(f"  vectorised FK speed-up  {ref_full_s / fk_s:8.1f}x")
    print(
        json.dumps(
            dict(
                frames=FRAMES,
                fk_s=fk_s,
                project_s=project_s,
                solve_s=solve_s,
                window_s=window_s,
                per_frame_fk_s=ref_full_s,
                fk_speedup=ref_full_s / fk_s,
            )
        )
    )


if __name__ == "__main__":
    main()
