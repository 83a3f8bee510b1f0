"""Frame rates: the supported range, the model's rate channel, resampling, and the jitter gate that
leaves clean motion alone at every rate."""

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.corruption import add_jitter_cm
from eld_blender.core.detect import correction_gate, jitter_cm, jitter_gate
from eld_blender.core.pipeline import PipelineSettings, window_inputs
from eld_blender.core.rates import FrameRateError, check_fps, rate_channel, resample, sample_at, upsample_by


@pytest.mark.parametrize("fps", [23.976, 24, 25, 29.97, 30, 50, 59.94, 60, 100, 120, 240])
def test_every_rate_users_have_is_accepted(fps):
    assert check_fps(fps) == pytest.approx(fps)


@pytest.mark.parametrize("fps", [12, 15, 23.5, 250, 1000, float("nan"), float("inf")])
def test_a_rate_outside_the_range_is_refused_with_what_is_supported(fps):
    with pytest.raises(FrameRateError, match="supports 23.976 to 240 fps"):
        check_fps(fps)


def test_the_rate_channel_is_zero_at_the_models_rate_and_grows_by_one_per_halving():
    assert rate_channel(120, 120) == 0.0
    assert rate_channel(60, 120) == pytest.approx(1.0)
    assert rate_channel(30, 120) == pytest.approx(2.0)
    assert rate_channel(240, 120) == pytest.approx(-1.0)
    take = np.cumsum(np.random.default_rng(0).normal(size=(300, 22, 3)), axis=0)
    settings = PipelineSettings(mask_input=True, rate_input=True)
    inputs, _ = window_inputs(take, np.zeros((300, 22), bool), settings, fps=30.0)
    assert inputs.shape[-1] == 66 + 22 + 1
    np.testing.assert_array_equal(inputs[..., -1], 2.0)
    assert not inputs[..., 66:88].any()  # the mask channels are untouched by the rate channel
    without, _ = window_inputs(take, np.zeros((300, 22), bool), PipelineSettings(mask_input=True))
    np.testing.assert_array_equal(without, inputs[..., :-1])


def test_resampling_to_a_rate_that_divides_is_every_kth_frame(cmu_dir):
    positions = take_model_positions(cmu_dir / "02_01.bvh")[0]
    np.testing.assert_array_equal(resample(positions, 120.0, 30.0), positions[::4])
    np.testing.assert_array_equal(resample(positions, 120.0, 24.0), positions[::5])
    assert len(resample(positions, 120.0, 25.0)) == (len(positions) - 1) * 25 // 120 + 1


def test_resampling_between_frames_keeps_constant_acceleration_exactly():
    """Catmull-Rom: a body falling at constant acceleration is resampled exactly between its frames
    (a straight line even into the end intervals), so a rate made from 120 fps adds no error of its own."""
    seconds = np.arange(60) / 120.0
    fall = np.stack([seconds * 100.0, -0.5 * 981.0 * seconds**2, np.full_like(seconds, 3.0)], axis=-1)
    at_50 = resample(fall, 120.0, 50.0)
    t = np.arange(len(at_50)) / 50.0
    inner = (t > 1 / 120.0) & (t < seconds[-2])  # the end intervals continue in a straight line
    expected = np.stack([t * 100.0, -0.5 * 981.0 * t**2, np.full_like(t, 3.0)], axis=-1)
    np.testing.assert_allclose(at_50[inner], expected[inner], atol=1e-9)
    line = np.arange(10.0)[:, None] * np.array([1.0, -2.0, 0.5])
    t = np.array([0.0, 0.25, 3.5, 8.9, 9.0])
    np.testing.assert_allclose(sample_at(line, t), t[:, None] * [1.0, -2.0, 0.5], atol=1e-12)


@pytest.mark.parametrize("factor", [2, 3, 4])
def test_upsampling_by_a_whole_factor_is_the_same_numbers_as_sampling_between_frames(cmu_dir, factor):
    """The pipeline's fast 2x for takes below 50 fps: exactly what sample_at gives, the take's own
    frames every factor-th, on a real take and on the shortest ones."""
    positions = take_model_positions(cmu_dir / "02_01.bvh")[0][::4]
    for take in (positions, positions[:2], positions[:3]):
        expected = sample_at(take, np.arange((len(take) - 1) * factor + 1) / factor)
        np.testing.assert_array_equal(upsample_by(take, factor), expected)
    np.testing.assert_array_equal(upsample_by(positions, factor)[::factor], positions)


@pytest.fixture(scope="module")
def takes(cmu_dir):
    names = ["02_01.bvh", "09_01.bvh", "05_03.bvh", "02_05.bvh.gz", "135_martial-acrnn07.bvh.gz"]
    return {name: take_model_positions(cmu_dir / name)[0] for name in names}


@pytest.mark.parametrize("fps", [24, 30, 60, 120])
def test_the_jitter_gate_leaves_clean_takes_and_takes_noisy_ones(takes, fps):
    """Walking, running, a dance, boxing and a martial-arts kick (none chose the thresholds): clean,
    the gate is shut at every rate; with 1 cm of jitter it is open; 0.5 cm is cleaned at 30 fps and up."""
    rng = np.random.default_rng(0)
    for name, positions in takes.items():
        take = resample(positions, 120.0, fps)
        assert jitter_gate(jitter_cm(take), fps) == 0.0, name
        assert jitter_gate(jitter_cm(add_jitter_cm(take, 1.0, rng)), fps) == 1.0, name
        if fps >= 30:
            assert jitter_gate(jitter_cm(add_jitter_cm(take, 0.5, rng)), fps) == 1.0, name
        estimate = np.median(jitter_cm(add_jitter_cm(take, 1.0, rng)))
        assert 0.9 < estimate < 1.15, name  # the estimate is the jitter's sigma, motion barely in it


def test_the_jitter_estimate_ignores_missing_frames_and_cannot_guess_without_frames(takes):
    take = takes["02_01.bvh"].copy()
    take[100:140, 5] = np.nan
    assert np.isfinite(jitter_cm(take)).all()
    assert jitter_gate(jitter_cm(take[:5]), 120.0) == 1.0  # too short to tell: the model decides


@pytest.mark.parametrize("fps", [24, 30, 120])
def test_the_correction_gate_takes_a_correction_of_jitter_and_not_one_of_motion(takes, fps):
    """On takes that did not choose the thresholds: the model's correction of a take with 0.5 cm of
    jitter is mostly jitter (taken whole); its correction of its own result reshapes motion (not taken)."""
    from eld_blender.core.normalize import bone_lengths
    from eld_blender.inference import load_model

    model, rng = load_model("eld"), np.random.default_rng(2)
    for name in ("02_01.bvh", "05_03.bvh", "02_05.bvh.gz"):
        take = resample(takes[name], 120.0, fps)[: 20 * fps]
        rest, none = bone_lengths(take[:1])[0], np.zeros(take.shape[:2], bool)
        noisy = add_jitter_cm(take, 0.5, rng)
        once = model.denoise(noisy, none, rest, fps=fps)
        assert correction_gate(jitter_cm(noisy - once)) == 1.0, name
        assert correction_gate(jitter_cm(once - model.denoise(once, none, rest, fps=fps))) == 0.0, name
        assert model.gated_denoise(once, none, rest, fps=fps)[1] == 0.0, name


def test_the_correction_gate_opens_where_it_cannot_tell():
    assert correction_gate(np.full(22, np.nan)) == 1.0
    assert correction_gate(np.full(22, 0.1)) == 0.0 and correction_gate(np.full(22, 1.0)) == 1.0
