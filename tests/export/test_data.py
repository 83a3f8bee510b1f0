"""The training corruption (model_export/data.py) on a real window."""

import numpy as np

from eld_blender.core.cmu import take_model_positions
from model_export.data import corrupt


def test_low_jitter_windows_get_0_1_to_1_5_cm_and_the_default_stream_is_unchanged(cmu_dir):
    clean = take_model_positions(cmu_dir / "09_01.bvh")[0][:120]
    sigmas = []
    for seed in range(40):
        noisy, missing = corrupt(clean, np.random.default_rng(seed), low_jitter=1.0)
        offsets = (noisy - clean)[~missing]
        sigmas.append(1.4826 * np.median(np.abs(offsets)))  # robust to the occasional spike
        a = corrupt(clean, np.random.default_rng(seed))
        b = corrupt(clean, np.random.default_rng(seed), low_jitter=0.0)
        np.testing.assert_array_equal(a[0], b[0])  # older models' training stays reproducible
    assert 0.08 < min(sigmas) and max(sigmas) < 1.7
    assert np.median(sigmas) < 0.6  # log-uniform over 0.1-1.5 cm: median about 0.39 cm
