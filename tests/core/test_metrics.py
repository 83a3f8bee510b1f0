"""Metrics against hand-computed values and on a real take."""

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.jointset import LEFT_KNEE, MODEL_JOINTS
from eld_blender.core.metrics import accel_error, ble_cm, masked_rmse_cm, mpjpe_cm, peak_speed_cm_s, rmse_cm


@pytest.fixture(scope="module")
def walk(cmu_dir):
    return take_model_positions(cmu_dir / "02_01.bvh")


def test_rmse_is_per_coordinate_and_mpjpe_per_joint(walk):
    positions, _ = walk
    shifted = positions + np.array([3.0, 0.0, 4.0])
    assert rmse_cm(shifted, positions) == pytest.approx(np.sqrt(25 / 3))
    assert mpjpe_cm(shifted, positions) == pytest.approx(5.0)


def test_ble_sums_bones_and_averages_frames(walk):
    positions, _ = walk
    assert ble_cm(positions + 7.0, positions) == pytest.approx(0.0, abs=1e-9)  # rigid move: no bone error
    stretched = positions.copy()
    foot_end = MODEL_JOINTS.index("rFoot_end")
    direction = positions[:, foot_end] - positions[:, MODEL_JOINTS.index("rFoot")]
    stretched[:, foot_end] += 2.0 * direction / np.linalg.norm(direction, axis=-1, keepdims=True)
    assert ble_cm(stretched, positions) == pytest.approx(2.0, rel=1e-9)  # one bone 2 cm longer, every frame


def test_masked_rmse_counts_masked_entries_only(walk):
    positions, _ = walk
    predicted = positions.copy()
    mask = np.zeros(positions.shape[:2], bool)
    mask[10:40, LEFT_KNEE] = True
    predicted[mask] += np.array([0.0, 6.0, 0.0])
    predicted[~mask] += 100.0  # errors outside the mask do not count
    assert masked_rmse_cm(predicted, positions, mask) == pytest.approx(np.sqrt(12.0))
    assert np.isnan(masked_rmse_cm(predicted, positions, np.zeros_like(mask)))


def test_acceleration_error_sees_jitter_not_offsets(walk):
    positions, fps = walk
    assert accel_error(positions + 5.0, positions, fps) == pytest.approx(0.0, abs=1e-9)
    jitter = positions + np.random.default_rng(0).normal(0, 0.5, positions.shape)
    # white noise of 0.5 cm: second differences have sigma 0.5*sqrt(6) cm per axis and frame^2,
    # their 3-D length has mean 1.596 sigma (chi distribution, 3 dof); in m/s^2
    expected = 0.5 * np.sqrt(6) * 1.596 * fps**2 / 100
    assert accel_error(jitter, positions, fps) == pytest.approx(expected, rel=0.03)


def test_peak_speed_of_a_walk(walk):
    positions, fps = walk
    wrists = [MODEL_JOINTS.index("rHand"), MODEL_JOINTS.index("lHand")]
    assert 100 < peak_speed_cm_s(positions, wrists, fps) < 800  # arm swing while walking: 1-8 m/s
