"""The training corruption (model_export/data.py) on a real window."""

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from model_export.data import Augment, TrainingTake, sample_window, training_corruption


def test_training_corruption_hides_what_it_marks_and_is_reproducible(cmu_dir):
    """NaN exactly where a joint is marked missing, jitter in about nine windows of ten, and one seed
    one corruption (training runs are reproducible)."""
    clean = take_model_positions(cmu_dir / "09_01.bvh")[0][:120]
    moved = 0
    for seed in range(40):
        noisy, missing = training_corruption(clean, np.random.default_rng(seed))
        np.testing.assert_array_equal(np.isnan(noisy).any(axis=-1), missing)
        np.testing.assert_array_equal(noisy, training_corruption(clean, np.random.default_rng(seed))[0])
        moved += bool(np.nanmax(np.abs(noisy - clean)) > 0.05)
    assert moved >= 30


def test_training_windows_are_the_take_as_captured_at_their_rate(cmu_dir):
    """A window at 30 fps is every fourth frame of the 120 fps take (nothing smoothed between), the
    rates spread log-uniformly, and a take too short for a low rate is sampled faster until it fits."""
    positions = take_model_positions(cmu_dir / "02_05.bvh.gz")[0]
    take = TrainingTake("02_05", "02", "boxing", positions)
    window, fps = sample_window(take, 100, 120, Augment(rates=(30.0, 30.0)), np.random.default_rng(0))
    assert fps == pytest.approx(30.0)
    np.testing.assert_allclose(window, positions[100 : 100 + 4 * 120 : 4], atol=1e-9)
    rates = [sample_window(take, 0, 120, Augment(rates=(22.0, 250.0)), np.random.default_rng(s))[1] for s in range(200)]
    assert 22.0 <= min(rates) < 30.0 and 200.0 < max(rates) <= 250.0
    assert 0.25 < np.mean(np.array(rates) < 50.0) < 0.45  # log-uniform: a third of the windows below 50 fps
    short = TrainingTake("09_01", "09", "running/jumping", take_model_positions(cmu_dir / "09_01.bvh")[0])
    window, fps = sample_window(short, 0, 120, Augment(rates=(24.0, 24.0)), np.random.default_rng(0))
    assert window.shape == (120, 22, 3) and fps == pytest.approx(120.0 * 119 / (len(short.positions) - 1))
