"""Rest bone lengths, body-size normalisation and the model's coordinate space."""

import numpy as np
import pytest

from eld_blender.core.asf_amc import read_asf
from eld_blender.core.bvh import read_bvh
from eld_blender.core.cmu import read_index, take_model_positions
from eld_blender.core.jointset import ASF_JOINT_MAP, CMU_BVH_JOINT_MAP, MODEL_JOINTS, rest_model_positions
from eld_blender.core.normalize import ModelSpace, body_scale, bone_lengths, rest_bone_lengths

LEG = [MODEL_JOINTS.index(n) for n in ("rShin", "rFoot", "lShin", "lFoot")]
ARM = [MODEL_JOINTS.index(n) for n in ("rForeArm", "rHand", "lForeArm", "lHand")]


@pytest.fixture(scope="module")
def reference_lengths(cmu_dir):
    return rest_bone_lengths(rest_model_positions(read_bvh(cmu_dir / "02_01.bvh").skeleton, CMU_BVH_JOINT_MAP))


def test_model_bones_are_rigid_in_the_data(cmu_dir, reference_lengths):
    positions, _ = take_model_positions(cmu_dir / "05_06.bvh.gz")
    lengths = bone_lengths(positions)
    assert np.abs(lengths - reference_lengths).max() < 1e-9
    assert 35 < reference_lengths[MODEL_JOINTS.index("rShin")] < 40  # thigh bone, cm


def test_other_subjects_scale_onto_the_reference_body(cmu_dir, reference_lengths):
    for subject in ("07", "09", "131", "135"):
        lengths = rest_bone_lengths(
            rest_model_positions(read_asf(cmu_dir / "asf_amc" / f"{subject}.asf"), ASF_JOINT_MAP)
        )
        scale = body_scale(lengths, reference_lengths)
        assert 0.8 < scale < 1.25
        normalised = lengths / scale
        assert normalised[LEG].sum() == pytest.approx(reference_lengths[LEG].sum(), rel=0.12)
        assert normalised[ARM].sum() == pytest.approx(reference_lengths[ARM].sum(), rel=0.12)


def test_a_rig_in_metres_gets_the_same_model_input(cmu_dir, reference_lengths):
    """A Mixamo-style rig in metres (scale 0.01) and with a missing bone gives the same model input."""
    positions, _ = take_model_positions(cmu_dir / "09_01.bvh")
    metres = positions * 0.01
    lengths = rest_bone_lengths(
        rest_model_positions(read_bvh(cmu_dir / "09_01.bvh").skeleton, CMU_BVH_JOINT_MAP) * 0.01
    )
    lengths[MODEL_JOINTS.index("head_end")] = np.nan  # unmapped on that rig
    scale = body_scale(lengths, reference_lengths)
    assert scale == pytest.approx(0.01, rel=1e-12)
    a, root_a = ModelSpace().to_model(positions)
    b, root_b = ModelSpace(body_scale=scale).to_model(metres)
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(ModelSpace(body_scale=scale).from_model(b, root_b), metres, atol=1e-6)


def test_every_take_fits_the_model_range(cmu_dir):
    worst = 0.0
    for take in read_index(cmu_dir):
        model_input, _ = ModelSpace().to_model(take_model_positions(take.path)[0])
        worst = max(worst, float(np.abs(model_input).max()))
    assert 0.6 < worst < 1.0  # inside tanh's range, and not wastefully small


def test_body_scale_needs_a_shared_bone(reference_lengths):
    with pytest.raises(ValueError):
        body_scale(np.full(22, np.nan), reference_lengths)
