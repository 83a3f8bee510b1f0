"""The paper's noise protocol and the realistic corruptions, on real takes, seeded."""

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.corruption import (
    add_jitter_cm,
    add_jitter_snr,
    add_spikes,
    apply_missing,
    gap_mask,
    random_occlusion_mask,
    snr_sigma_cm,
)
from eld_blender.core.jointset import LEFT_KNEE


@pytest.fixture(scope="module")
def dance(cmu_dir):
    return take_model_positions(cmu_dir / "05_03.bvh")[0]


@pytest.mark.parametrize("snr_db", [1.0, 10.0, 20.0])
def test_jitter_has_the_asked_snr_per_channel_and_segment(dance, snr_db):
    noisy, sigma = add_jitter_snr(dance, snr_db, np.random.default_rng(0))
    relative = dance - dance[:, :1]
    noise = noisy - dance
    n_seg = len(dance) // 120
    realised = []
    for s in range(n_seg):  # full segments only
        sl = slice(120 * s, 120 * (s + 1))
        power = np.mean(relative[sl, 1:] ** 2)
        realised.append(10 * np.log10(power / np.mean(noise[sl, 1:] ** 2)))
    assert np.mean(realised) == pytest.approx(snr_db, abs=0.15)
    assert np.abs(noise[:, 0]).max() == 0.0  # the root has no root-relative signal, hence no noise
    # sigma is logged in cm: at 20 dB about a tenth of a joint's distance from the root
    assert sigma.shape == dance.shape and np.all(sigma >= 0)
    rms_distance = np.sqrt(np.mean(relative[:, 1:] ** 2))
    assert np.mean(sigma[:, 1:]) == pytest.approx(rms_distance * 10 ** (-snr_db / 20), rel=0.35)


def test_sigma_in_cm_is_logged(dance, caplog):
    with caplog.at_level("INFO", logger="eld_blender.core.corruption"):
        add_jitter_snr(dance, 10, np.random.default_rng(0))
    assert "10.0 dB SNR: sigma" in caplog.text and " cm" in caplog.text


def test_corruption_is_reproducible_from_its_seed(dance):
    a, _ = add_jitter_snr(dance, 10, np.random.default_rng(42))
    b, _ = add_jitter_snr(dance, 10, np.random.default_rng(42))
    c, _ = add_jitter_snr(dance, 10, np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    m1 = gap_mask(len(dance), 22, LEFT_KNEE, 60, np.random.default_rng(5))
    m2 = gap_mask(len(dance), 22, LEFT_KNEE, 60, np.random.default_rng(5))
    np.testing.assert_array_equal(m1, m2)


def test_sigma_is_constant_within_a_segment(dance):
    sigma = snr_sigma_cm(dance, 10)
    assert np.all(sigma[:120] == sigma[0])
    assert not np.allclose(sigma[0], sigma[120])


@pytest.mark.parametrize("gap", [30, 60, 120])
def test_knee_gap_is_one_contiguous_run_per_segment(gap):
    n = 600
    mask = gap_mask(n, 22, LEFT_KNEE, gap, np.random.default_rng(1))
    assert mask[:, np.arange(22) != LEFT_KNEE].sum() == 0
    knee = mask[:, LEFT_KNEE]
    for s in range(n // 120):
        seg = knee[120 * s : 120 * (s + 1)]
        assert seg.sum() == gap
        run = np.flatnonzero(seg)
        assert run[-1] - run[0] + 1 == gap


@pytest.mark.parametrize("gap, expected_last", [(30, 30), (60, 50)])
def test_last_short_segment_gets_a_gap_that_fits(gap, expected_last):
    """650 frames: five full segments and a last one of 50 frames."""
    for seed in range(20):
        mask = gap_mask(650, 22, LEFT_KNEE, gap, np.random.default_rng(seed))
        assert mask[600:, LEFT_KNEE].sum() == expected_last


def test_gap_too_long_is_refused():
    with pytest.raises(ValueError):
        gap_mask(240, 22, 0, 121, np.random.default_rng(0))


def test_missing_entries_become_nan_and_nothing_else_changes(dance):
    mask = gap_mask(len(dance), 22, LEFT_KNEE, 30, np.random.default_rng(2))
    missing = apply_missing(dance, mask)
    assert np.isnan(missing[mask]).all()
    np.testing.assert_array_equal(missing[~mask], dance[~mask])
    zeros = apply_missing(dance, mask, fill=0.0)  # the paper's M ⊙ X
    assert (zeros[mask] == 0).all()


def test_fixed_sigma_jitter(dance):
    noisy = add_jitter_cm(dance, 0.5, np.random.default_rng(3))
    assert np.std(noisy - dance) == pytest.approx(0.5, rel=0.03)


def test_spikes_are_single_frame_pops_of_the_asked_size(dance):
    noisy, spikes = add_spikes(dance, np.random.default_rng(4), rate=0.01, magnitude_cm=20.0)
    offset = np.linalg.norm(noisy - dance, axis=-1)
    assert spikes.mean() == pytest.approx(0.01, rel=0.3)
    assert (offset[~spikes] == 0).all()
    assert offset[spikes].min() >= 10.0 - 1e-9 and offset[spikes].max() <= 20.0 + 1e-9


def test_random_occlusions_hit_random_joints_in_bounded_gaps():
    mask = random_occlusion_mask(
        5000, 22, np.random.default_rng(6), gaps_per_joint_per_1000_frames=1.0, min_frames=5, max_frames=40
    )
    assert not mask[:, 0].any()  # the root is never occluded by default
    assert (mask.any(axis=0)[1:]).sum() >= 15  # many different joints are hit
    padded = np.vstack([np.zeros((1, 22), bool), mask, np.zeros((1, 22), bool)]).astype(int)
    edges = np.diff(padded, axis=0)
    starts, ends = np.nonzero(edges == 1), np.nonzero(edges == -1)
    lengths = ends[0] - starts[0]
    assert lengths.min() >= 1 and lengths.max() <= 80  # overlapping gaps can merge
    assert 0.002 < mask.mean() < 0.05
