"""ASF/AMC, the paper's own format: every file reads, and its kinematics agree with the BVH of the same take."""

import numpy as np
import pytest

from eld_blender.core.asf_amc import ASFError, parse_amc, read_amc, read_asf
from eld_blender.core.bvh import read_bvh
from eld_blender.core.jointset import ASF_JOINT_MAP, CMU_BVH_JOINT_MAP, MODEL_JOINTS, skeleton_model_positions
from eld_blender.core.skeleton import local_transforms, motion_positions

AMC_FRAMES = {"07_01": 316, "07_04": 449, "07_05": 517, "07_06": 417, "09_06": 141, "131_04": 1086, "135_06": 3261}


def _angle_deg(a, b, c):
    u, v = a - b, c - b
    cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


@pytest.mark.parametrize("take, frames", sorted(AMC_FRAMES.items()))
def test_every_amc_take_reads_with_its_subject_skeleton(cmu_dir, take, frames):
    skel = read_asf(cmu_dir / "asf_amc" / f"{take.split('_')[0]}.asf")
    assert skel.n_joints == 31 and skel.joint_names[0] == "root"
    motion = read_amc(cmu_dir / "asf_amc" / f"{take}.amc", skel)
    assert motion.n_frames == frames
    positions = motion_positions(motion)
    assert np.isfinite(positions).all()
    # an adult: the base of the skull 110-190 cm above the lower toe joint, in the median frame
    head = positions[:, skel.index("head"), 1]
    feet = np.minimum(positions[:, skel.index("ltoes"), 1], positions[:, skel.index("rtoes"), 1])
    height = np.median(head - feet)
    assert 110 < height < 190, height


def test_asf_units_are_converted_to_cm(cmu_dir):
    skel = read_asf(cmu_dir / "asf_amc" / "07.asf")
    # lfemur: length 6.92462 in units of 0.45 inch -> 39.08 cm, the parent offset of ltibia
    assert np.linalg.norm(skel.offsets[skel.index("ltibia")]) == pytest.approx(6.92462 / 0.45 * 2.54, rel=1e-6)


def test_asf_kinematics_match_the_bvh_conversion_of_the_same_take(cmu_dir):
    """07_01 exists as AMC and as BVH (retargeted to another body): joint angles must agree."""
    skel = read_asf(cmu_dir / "asf_amc" / "07.asf")
    amc = read_amc(cmu_dir / "asf_amc" / "07_01.amc", skel)
    t, r = local_transforms(amc)
    asf_pos = skeleton_model_positions(skel, r, t, ASF_JOINT_MAP)
    bvh = read_bvh(cmu_dir / "07_01.bvh.gz", drop_first_frame=True)
    t, r = local_transforms(bvh)
    bvh_pos = skeleton_model_positions(bvh.skeleton, r, t, CMU_BVH_JOINT_MAP)
    assert len(asf_pos) == len(bvh_pos) == 316
    ix = MODEL_JOINTS.index
    for side in "lr":
        for a, b, c in (
            (f"{side}Shldr", f"{side}ForeArm", f"{side}Hand"),
            (f"{side}Thigh", f"{side}Shin", f"{side}Foot"),
        ):
            ang_asf = _angle_deg(asf_pos[:, ix(a)], asf_pos[:, ix(b)], asf_pos[:, ix(c)])
            ang_bvh = _angle_deg(bvh_pos[:, ix(a)], bvh_pos[:, ix(b)], bvh_pos[:, ix(c)])
            assert np.corrcoef(ang_asf, ang_bvh)[0, 1] > 0.9, (a, b, c)
            # retargeting shifts rest angles (carrying angle of the elbow) but keeps the motion
            centred = (ang_asf - ang_asf.mean()) - (ang_bvh - ang_bvh.mean())
            assert np.median(np.abs(centred)) < 6.0, (a, b, c)
    # the walk goes the same way in both: the root's path correlates along the walking axis
    assert np.corrcoef(asf_pos[:, 0, 2], bvh_pos[:, 0, 2])[0, 1] > 0.99


def test_truncated_amc_raises(cmu_dir):
    skel = read_asf(cmu_dir / "asf_amc" / "09.asf")
    text = (cmu_dir / "asf_amc" / "09_06.amc").read_text()
    with pytest.raises(ASFError):
        parse_amc(text[: len(text) - 40], skel)


def test_amc_with_wrong_dof_count_raises(cmu_dir):
    skel = read_asf(cmu_dir / "asf_amc" / "09.asf")
    text = (cmu_dir / "asf_amc" / "09_06.amc").read_text().replace("\nrradius ", "\nrradius 1.0 ")
    with pytest.raises(ASFError, match="dof"):
        parse_amc(text, skel)
