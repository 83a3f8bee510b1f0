"""Our BVH reader and forward kinematics against Blender's own BVH importer, on real takes."""

import bpy
import numpy as np
import pytest

from eld_blender.core.bvh import read_bvh
from eld_blender.core.skeleton import forward_kinematics, local_transforms, tail_positions

from .takes import import_bvh

# Blender's importer turns BVH (Y up) into Blender's Z up: (x, y, z) -> (x, -z, y)
BVH_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@pytest.mark.parametrize("take", ["02_01.bvh", "135_martial-acrnn04.bvh.gz", "05_06.bvh.gz"])
def test_joint_positions_match_blenders_bvh_importer(blender, cmu_dir, tmp_path, take):
    armature = import_bvh(cmu_dir / take, tmp_path)
    motion = read_bvh(cmu_dir / take)
    translations, rotations = local_transforms(motion)
    positions, world_rot = forward_kinematics(motion.skeleton, rotations, translations)
    tails = tail_positions(motion.skeleton, positions, world_rot)
    names = motion.skeleton.joint_names
    assert [b.name for b in armature.pose.bones] == list(names)
    scene = bpy.context.scene
    worst_head = worst_tail = 0.0
    frames = np.unique(np.linspace(0, motion.n_frames - 1, 12).astype(int))
    for frame in frames:
        scene.frame_set(scene.frame_start + int(frame))  # Blender puts file frame 0 on frame_start
        world = np.array(armature.matrix_world)
        heads = np.array([armature.pose.bones[n].head for n in names]) @ world[:3, :3].T + world[:3, 3]
        tips = np.array([armature.pose.bones[n].tail for n in names]) @ world[:3, :3].T + world[:3, 3]
        worst_head = max(worst_head, np.abs(heads - positions[frame] @ BVH_TO_BLENDER.T).max())
        worst_tail = max(worst_tail, np.abs(tips - tails[frame] @ BVH_TO_BLENDER.T).max())
    assert worst_head < 1e-3, worst_head  # cm
    assert worst_tail < 1e-3, worst_tail
