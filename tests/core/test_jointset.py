"""The model's joint set is the joints that move in the data, and joint maps resolve onto armatures."""

import numpy as np
import pytest

from eld_blender.core.asf_amc import read_asf
from eld_blender.core.bvh import read_bvh
from eld_blender.core.jointset import (
    ASF_JOINT_MAP,
    CMU_BVH_JOINT_MAP,
    LEFT_KNEE,
    MODEL_JOINTS,
    MODEL_PARENTS,
    MOVING_JOINTS,
    BonePoint,
    JointMap,
    skeleton_model_positions,
)
from eld_blender.core.skeleton import local_transforms


def test_joint_set_shape():
    assert len(MODEL_JOINTS) == 22 and len(MOVING_JOINTS) == 17
    assert MODEL_PARENTS[0] == -1 and (MODEL_PARENTS[1:] >= 0).all()
    assert (MODEL_PARENTS < np.arange(22)).all()  # parents first
    assert MODEL_JOINTS[LEFT_KNEE] == "lShin"


@pytest.mark.parametrize("take", ["02_05.bvh.gz", "05_06.bvh.gz", "14_07.bvh.gz", "135_martial-acrnn05.bvh.gz"])
def test_moving_joints_are_exactly_those_the_data_animates(cmu_dir, take):
    motion = read_bvh(cmu_dir / take, drop_first_frame=True)
    _, rotations = local_transforms(motion)
    spread = rotations.std(axis=0).max(axis=(1, 2))  # (joints,)
    moving = {n for n, s in zip(motion.skeleton.joint_names, spread, strict=True) if s > 1e-6}
    assert moving == set(MOVING_JOINTS)


def test_cmu_and_asf_maps_cover_every_model_joint(cmu_dir):
    bvh = read_bvh(cmu_dir / "02_01.bvh").skeleton
    asf = read_asf(cmu_dir / "asf_amc" / "07.asf")
    for skel, jmap in ((bvh, CMU_BVH_JOINT_MAP), (asf, ASF_JOINT_MAP)):
        resolved = jmap.resolve(skel.joint_names)
        assert resolved.missing == () and resolved.unknown_bones == ()


def test_unmapped_model_joints_are_missing_and_nan(cmu_dir):
    motion = read_bvh(cmu_dir / "09_01.bvh", drop_first_frame=True)
    partial = JointMap({k: v for k, v in CMU_BVH_JOINT_MAP.points.items() if not k.startswith("l")})
    resolved = partial.resolve(motion.skeleton.joint_names)
    assert set(resolved.missing) == {n for n in MODEL_JOINTS if n.startswith("l")}
    t, r = local_transforms(motion)
    pos = skeleton_model_positions(motion.skeleton, r, t, partial)
    left = [MODEL_JOINTS.index(n) for n in resolved.missing]
    assert np.isnan(pos[:, left]).all()
    assert np.isfinite(np.delete(pos, left, axis=1)).all()


def test_a_map_naming_absent_bones_reports_them():
    jmap = JointMap({"hip": BonePoint("Hips"), "head": BonePoint("Head")})
    resolved = jmap.resolve(["Hips", "Spine"])
    assert resolved.unknown_bones == ("Head",)
    assert "head" in resolved.missing and "hip" not in resolved.missing


def test_a_map_of_unknown_joints_or_ends_is_refused():
    with pytest.raises(ValueError):
        JointMap({"elbow": BonePoint("x")})
    with pytest.raises(ValueError):
        BonePoint("x", "middle")
