"""Spike and bone-length detection on real CMU takes."""

import numpy as np

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.corruption import add_spikes
from eld_blender.core.detect import bone_length_violations, detect_spikes
from eld_blender.core.normalize import bone_lengths

TAKES = ["02_01.bvh", "05_06.bvh.gz", "135_martial-acrnn04.bvh.gz", "09_01.bvh", "09_12.bvh.gz"]


def test_spikes_are_found_and_clean_motion_is_left_alone(cmu_dir):
    rng = np.random.default_rng(3)
    false_alarms = frames = found = planted = 0
    for name in TAKES:
        positions, _ = take_model_positions(cmu_dir / name)
        false_alarms += int(detect_spikes(positions).sum())
        frames += positions.shape[0] * positions.shape[1]
        noisy, planted_mask = add_spikes(positions, rng, rate=0.005, magnitude_cm=15.0)
        found += int((detect_spikes(noisy) & planted_mask).sum())
        planted += int(planted_mask.sum())
    print(f"spikes found {found}/{planted}, false alarms {false_alarms}/{frames} joint-frames")
    assert found >= 0.95 * planted
    assert false_alarms <= 0.001 * frames  # boxing, martial arts and dancing included


def test_a_spike_is_one_frame_not_its_neighbours():
    t = np.linspace(0, 2 * np.pi, 200)
    positions = np.stack([np.sin(t), np.cos(t), t], axis=-1)[:, None, :] * 30.0  # one joint, smooth, cm
    positions[100, 0, 1] += 10.0
    spikes = detect_spikes(positions)
    assert np.flatnonzero(spikes[:, 0]).tolist() == [100]


def test_stretched_bones_mark_their_child_joint(cmu_dir):
    positions, _ = take_model_positions(cmu_dir / "02_01.bvh")
    rest = bone_lengths(positions[:1])[0]
    assert not bone_length_violations(positions, rest).any()
    stretched = positions.copy()
    stretched[50:60, 7] += np.array([0.0, 8.0, 0.0])  # rForeArm moved off the upper arm
    violations = bone_length_violations(stretched, rest)
    assert set(np.flatnonzero(violations.any(axis=0))) <= {7, 8}  # the elbow and, through it, the wrist's bone
    assert violations[50:60, 7].all() and not violations[:50].any() and not violations[60:].any()


def test_fill_gaps_faults_leave_known_missing_joints_alone_and_can_skip_the_bone_check(cmu_dir):
    """``detect_faults`` is what Fill Gaps adds to the missing joints (the cleanup and the
    evaluation's add-on path both call it): spikes and stretched bones, never a joint already
    missing; without the bone check only spikes."""
    from eld_blender.core.cleanup import detect_faults

    positions, _ = take_model_positions(cmu_dir / "02_01.bvh")
    rest = bone_lengths(positions[:1])[0]
    noisy, planted = add_spikes(positions, np.random.default_rng(5), rate=0.005, magnitude_cm=20.0)
    noisy[50:60, 7] += np.array([0.0, 8.0, 0.0])  # a stretched elbow
    missing = np.zeros(planted.shape, bool)
    missing[:, 3] = True  # the neck lost throughout
    found = detect_faults(noisy, missing, rest, threads=2)
    spikes, stretched = found["spikes"], found["stretched"]
    assert set(found) == {"spikes", "stretched"}  # no rate given: no faults looked for
    assert (spikes & planted).sum() >= 0.9 * (planted & ~missing).sum()  # 31 of 33 here
    assert not (spikes & missing).any() and not (stretched & missing).any()
    assert stretched[50:60, 7].all()
    only = detect_faults(noisy, missing, rest, check_bone_lengths=False)
    np.testing.assert_array_equal(only["spikes"], spikes)
    assert not only["stretched"].any()


def test_the_fast_medians_are_numpys_medians_with_missing_values_left_out():
    """The detectors' medians (one partition of a contiguous copy, a loop only over columns with a
    gap) give exactly numpy's numbers: a threshold decided on them decides the same frames."""
    import warnings

    from eld_blender.core.detect import _block_medians, column_medians, last_axis_medians

    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 10, 11, 1000, 1001):
        values = rng.standard_normal((n, 6))
        values[:, 1] = 1.0  # ties
        assert np.array_equal(last_axis_medians(values.T), np.median(values, axis=0))
        values[rng.random(values.shape) < 0.1] = np.nan  # scattered gaps
        values[: n // 2, 2], values[:, 3] = np.nan, np.nan  # a long gap, a joint never seen
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # nanmedian of a column with nothing seen
            expected = np.nanmedian(values, axis=0)
        assert np.array_equal(column_medians(values), expected, equal_nan=True)
    for share in (
        0.0,
        0.002,
        0.2,
    ):  # no gaps, a few blocks with one, gaps all over (an infinite value kept, as numpy keeps it)
        blocks = rng.standard_normal((40, 60, 22))
        blocks[rng.random(blocks.shape) < share] = np.nan
        blocks[5, :, 4] = np.nan
        blocks[7, :3, 2] = np.inf
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            expected = np.nanmedian(blocks, axis=1)
        assert np.array_equal(_block_medians(blocks), expected, equal_nan=True)
