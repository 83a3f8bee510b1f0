"""Windowing: split and blend are exact for an identity model at every take length."""

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.windowing import blend_windows, split_windows, window_starts

WINDOW, HOP = 120, 60


@pytest.mark.parametrize("n_frames", [1, 7, 119, 120, 121, 179, 180, 241, 1000])
def test_identity_model_gives_the_take_back_exactly(cmu_dir, n_frames):
    positions, _ = take_model_positions(cmu_dir / "05_02.bvh.gz")
    take = positions[:n_frames].reshape(n_frames, -1)
    windows = split_windows(take, WINDOW, HOP)
    assert windows.shape == (len(window_starts(n_frames, WINDOW, HOP)), WINDOW, 66)
    np.testing.assert_allclose(blend_windows(windows, n_frames, HOP), take, rtol=0, atol=1e-12)


def test_windows_cover_the_take_and_end_on_its_last_frame():
    starts = window_starts(1000, WINDOW, HOP)
    assert starts[0] == 0 and starts[-1] == 1000 - WINDOW
    assert np.all(np.diff(starts) <= HOP)
    assert list(window_starts(80, WINDOW, HOP)) == [0]  # shorter than a window: one, padded


def test_short_take_is_padded_with_its_last_frame():
    take = np.arange(30.0)[:, None]
    windows = split_windows(take, WINDOW, HOP)
    assert windows.shape == (1, WINDOW, 1)
    assert (windows[0, 30:, 0] == 29.0).all()


def test_cross_fade_is_smooth_between_disagreeing_windows():
    """Two windows that disagree by 1.0 blend without a step: the largest frame-to-frame change is small."""
    n = 180
    windows = np.stack([np.zeros((WINDOW, 1)), np.ones((WINDOW, 1))])
    blended = blend_windows(windows, n, HOP)[:, 0]
    assert blended[0] == 0.0 and blended[-1] == 1.0
    assert np.abs(np.diff(blended)).max() < 3.0 / (WINDOW - HOP)  # a ramp across the overlap, not a jump
    assert np.all(np.diff(blended) >= -1e-12)


def test_bad_window_settings_are_refused():
    with pytest.raises(ValueError):
        window_starts(100, 120, 0)
    with pytest.raises(ValueError):
        window_starts(100, 60, 120)
    with pytest.raises(ValueError):
        blend_windows(np.zeros((3, WINDOW, 1)), 100, HOP)


@pytest.mark.parametrize("n_frames", [1, 20, 32, 33, 500])
def test_mean_blend_averages_every_window_over_a_frame(cmu_dir, n_frames):
    """SmoothNet's blend (windows at every frame, outputs averaged): an identity model gives the take
    back, and each frame is the plain mean of what the windows over it say."""
    positions, _ = take_model_positions(cmu_dir / "05_02.bvh.gz")
    take = positions[:n_frames].reshape(n_frames, -1)
    windows = split_windows(take, 32, 1)
    np.testing.assert_allclose(blend_windows(windows, n_frames, 1, mean=True), take, rtol=0, atol=1e-12)
    said = np.random.default_rng(0).normal(size=windows.shape[:2])  # window w says said[w, k] of frame w + k
    starts = window_starts(n_frames, 32, 1)
    expected = [np.mean([said[w, f - s] for w, s in enumerate(starts) if s <= f < s + 32]) for f in range(n_frames)]
    np.testing.assert_allclose(blend_windows(said, n_frames, 1, mean=True), expected, rtol=0, atol=1e-12)
