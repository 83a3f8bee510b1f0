"""The kinematic fill of a lost knee, on real CMU takes."""

import numpy as np

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.jointset import MODEL_JOINTS
from eld_blender.core.metrics import masked_rmse_cm
from eld_blender.core.normalize import bone_lengths
from model_export import baselines

KNEE, HIP, ANKLE = (MODEL_JOINTS.index(n) for n in ("lShin", "lThigh", "lFoot"))


def test_a_lost_knee_is_put_on_the_legs_bones_and_beats_interpolation(cmu_dir):
    """A walk and a run with the left knee lost for 60 of every 120 frames (and for the whole take):
    the knee sits at the thigh's and shin's rest lengths from hip and ankle, and is far closer to the
    truth than interpolation across the gap (or, lost throughout, than the hip the interpolators put it on)."""
    for name in ("02_01.bvh", "09_01.bvh"):
        truth, _fps = take_model_positions(cmu_dir / name)
        rest = bone_lengths(truth[:1])[0]
        lost = np.zeros(truth.shape[:2], bool)
        lost[(np.arange(len(truth)) % 120) >= 60, KNEE] = True
        for missing in (lost, np.zeros_like(lost) | (np.arange(22) == KNEE)[None]):
            noisy = np.where(missing[..., None], np.nan, truth)
            filled = baselines.kinematic_fill(noisy, rest, sigma_frames=0)
            at = missing[:, KNEE]
            thigh = np.linalg.norm(filled[at, KNEE] - filled[at, HIP], axis=-1)
            shin = np.linalg.norm(filled[at, ANKLE] - filled[at, KNEE], axis=-1)
            reach = np.linalg.norm(filled[at, ANKLE] - filled[at, HIP], axis=-1)
            bent = reach < rest[KNEE] + rest[ANKLE] - 1e-6  # a straight leg keeps the knee on the line
            np.testing.assert_allclose(thigh[bent], rest[KNEE], atol=1e-6)
            np.testing.assert_allclose(shin[bent], rest[ANKLE], atol=1e-6)
            kinematic = masked_rmse_cm(filled, truth, missing)
            linear = masked_rmse_cm(baselines.linear_fill(noisy), truth, missing)
            assert kinematic < 0.5 * linear and kinematic < 4.0, (name, kinematic, linear)
            seen = ~missing
            np.testing.assert_array_equal(filled[seen], truth[seen])  # sigma 0: the seen joints as they are


def test_the_kinematic_fill_is_run_on_the_gap_protocols_only():
    assert "kinematic" in baselines.methods_for("gap")
    assert "kinematic" not in baselines.methods_for("snr") and "gaussian" in baselines.methods_for("snr")
