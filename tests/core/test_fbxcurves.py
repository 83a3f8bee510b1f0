"""FBX curves of a take in numpy, as Blender's exporter bakes them (core.fbxcurves), on a real take."""

import numpy as np

from eld_blender.core.bvh import read_bvh
from eld_blender.core.fbxcurves import KTIME_PER_SECOND, bone_curves, held, key_times
from eld_blender.core.rotations import euler_to_matrix
from eld_blender.core.skeleton import forward_kinematics, local_transforms


def test_the_bone_curves_put_every_bone_back_where_the_take_has_it_and_turn_smoothly(cmu_dir):
    motion = read_bvh(cmu_dir / "02_01.bvh")
    translations, rotations = local_transforms(motion)
    skeleton = motion.skeleton
    locations, degrees = bone_curves(skeleton, rotations, translations)
    heads, world = forward_kinematics(skeleton, rotations, translations)
    turns = euler_to_matrix(np.deg2rad(degrees), "XYZ")  # each bone's turn from its parent
    for j, p in enumerate(skeleton.parents):  # chained back, the take's own armature-space pose
        parent_rot = np.broadcast_to(np.eye(3), world[:, j].shape) if p < 0 else world[:, p]
        parent_head = np.zeros(3) if p < 0 else heads[:, p]
        np.testing.assert_allclose(parent_rot @ turns[:, j], world[:, j], atol=1e-9)
        np.testing.assert_allclose(parent_head + np.einsum("fij,fj->fi", parent_rot, locations[:, j]), heads[:, j],
                                   atol=1e-9)  # fmt: skip
    assert np.abs(np.diff(degrees, axis=0)).max() < 90.0  # no 360-degree jumps between frames


def test_key_times_count_from_the_first_frame_in_fbx_time():
    times = key_times(4, 30.0)
    assert times.dtype == np.int64 and times[0] == 0 and times[3] == KTIME_PER_SECOND // 10
    assert held(np.full(5, 1.0) + [0, 1e-7, -1e-7, 0, 0]) and not held(np.array([1.0, 1.001]))
