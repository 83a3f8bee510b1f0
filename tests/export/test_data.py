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


def test_a_window_cut_from_a_longer_clip_has_its_gaps_filled_from_the_whole_clip(cmu_dir):
    """SmoothNet's training windows come from the middle of 120 corrupted frames (here 32 of them): the knee
    lost over the whole window is filled from the clip's frames either side, as the add-on fills a take,
    and the target is the clean middle."""
    from eld_blender.core.jointset import LEFT_KNEE
    from eld_blender.core.pipeline import PipelineSettings
    from model_export.data import make_example, reference_bone_lengths

    clean = take_model_positions(cmu_dir / "09_01.bvh")[0][:120]
    reference = reference_bone_lengths([TrainingTake("09_01", "09", "running/jumping", clean)])
    settings = PipelineSettings(window=32, hop=22, fill="interpolate", root_track=True, blend="mean")
    missing = np.zeros(clean.shape[:2], bool)
    missing[30:90, LEFT_KNEE] = True
    noisy = np.where(missing[..., None], np.nan, clean)
    x, y = make_example(clean, noisy, missing, settings, reference, 120.0, first=44)
    whole, target = make_example(clean[44:76], noisy[44:76], missing[44:76], settings, reference, 120.0)
    np.testing.assert_allclose(y, target, atol=1e-6)  # the clean middle, in the same frame
    knee = slice(3 * LEFT_KNEE, 3 * LEFT_KNEE + 3)
    assert np.linalg.norm(x[:, knee], axis=1).min() > 0.15  # filled from frames 29 and 90, not 0 at the root
    assert np.abs(whole[:, knee]).max() == 0.0  # the window alone has nothing to fill it from
    others = np.ones(x.shape[1], bool)
    others[knee] = False
    np.testing.assert_allclose(x[:, others], whole[:, others], atol=1e-6)  # the same window, the knee aside
