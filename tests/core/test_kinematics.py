"""Forward kinematics: vectorised result equals a plain per-frame chain of 4x4 matrices."""

import numpy as np
import pytest

from eld_blender.core.asf_amc import read_amc, read_asf
from eld_blender.core.bvh import read_bvh
from eld_blender.core.skeleton import forward_kinematics, local_transforms, rest_positions, tail_positions


def _reference_fk(skel, rotations, translations, frame):
    """One frame, one joint at a time, with homogeneous matrices: the definition in skeleton.py."""
    world = []
    for j in range(skel.n_joints):
        rest = np.eye(4)
        rest[:3, :3] = skel.rest_rotations[j]
        rest[:3, 3] = skel.offsets[j]
        local = np.eye(4)
        local[:3, :3] = rotations[frame, j]
        move = np.eye(4)
        move[:3, 3] = translations[frame, j]
        parent = world[skel.parents[j]] if skel.parents[j] >= 0 else np.eye(4)
        world.append(parent @ rest @ move @ local)
    return np.array([w[:3, 3] for w in world])


@pytest.mark.parametrize("kind", ["bvh", "asf"])
def test_vectorised_fk_equals_per_frame_reference(cmu_dir, kind):
    if kind == "bvh":
        motion = read_bvh(cmu_dir / "05_03.bvh", drop_first_frame=True)
    else:
        motion = read_amc(cmu_dir / "asf_amc" / "09_06.amc", read_asf(cmu_dir / "asf_amc" / "09.asf"))
    translations, rotations = local_transforms(motion)
    positions, _ = forward_kinematics(motion.skeleton, rotations, translations)
    for frame in (0, 17, motion.n_frames - 1):
        ref = _reference_fk(motion.skeleton, rotations, translations, frame)
        np.testing.assert_allclose(positions[frame], ref, atol=1e-9)


def test_rest_pose_is_the_sum_of_offsets(cmu_dir):
    skel = read_bvh(cmu_dir / "02_01.bvh").skeleton
    rest = rest_positions(skel)
    j = skel.index("rFoot")
    chain, k = [], j
    while k >= 0:
        chain.append(k)
        k = skel.parents[k]
    np.testing.assert_allclose(rest[j], skel.offsets[chain].sum(axis=0), atol=1e-12)


def test_root_matrix_moves_and_scales_the_whole_take(cmu_dir):
    motion = read_bvh(cmu_dir / "09_01.bvh")
    t, r = local_transforms(motion)
    plain, _ = forward_kinematics(motion.skeleton, r, t)
    m = np.eye(4)
    m[:3, :3] = 0.01 * np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    m[:3, 3] = [1, 2, 3]
    moved, world_rot = forward_kinematics(motion.skeleton, r, t, root_matrix=m)
    np.testing.assert_allclose(moved, plain @ m[:3, :3].T + m[:3, 3], atol=1e-9)
    tails = tail_positions(motion.skeleton, moved, world_rot)
    assert np.isfinite(tails).all()


def test_only_the_bones_that_place_the_model_joints_are_posed(cmu_dir):
    """The mapped bones and those above them: a CMU take's fingers and eyes are left out (NaN), and
    what is posed is as the whole skeleton's kinematics places it."""
    from eld_blender.core.jointset import CMU_BVH_JOINT_MAP

    motion = read_bvh(cmu_dir / "02_01.bvh")
    skel = motion.skeleton
    used = CMU_BVH_JOINT_MAP.resolve(skel.joint_names).bones_used(skel.parents)
    names = [skel.joint_names[j] for j in np.flatnonzero(~used)]
    assert "lIndex1" in names and "rThumb2" in names and "hip" not in names and "lFoot" not in names
    assert used.sum() == 21, used.sum()
    t, r = local_transforms(motion)
    whole, whole_rot = forward_kinematics(skel, r, t)
    part, part_rot = forward_kinematics(skel, r, t, joints=used)
    np.testing.assert_array_equal(part[:, used], whole[:, used])
    np.testing.assert_array_equal(part_rot[:, used], whole_rot[:, used])
    assert np.isnan(part[:, ~used]).all() and np.isnan(part_rot[:, ~used]).all()
