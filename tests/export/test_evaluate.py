"""evaluate.py on a small folder of real takes: records, tables, plots, and sane baselines."""

import json
import os

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from model_export import evaluate

FIELDS = {
    "protocol",
    "snr_db",
    "gap_frames",
    "motion_type",
    "method",
    "rmse_cm",
    "masked_rmse_cm",
    "ble_cm",
    "mpjpe_cm",
    "accel_error",
    "peak_speed_ratio",
    "n_windows",
    "rmse_every_frame_cm",
    "glitch_frames",
}


def test_quick_evaluation_writes_results_and_baselines_beat_the_noise(cmu_dir, smoke_onnx, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    for name in ("09_01.bvh", "02_05.bvh.gz"):
        os.symlink(cmu_dir / name, data / name)
    (data / "index.csv").write_text("file,subject,motion_type\n09_01.bvh,09,running/jumping\n02_05.bvh.gz,02,boxing\n")
    out = tmp_path / "out"
    assert evaluate.main(["--data", str(data), "--out", str(out), "--model", str(smoke_onnx), "--quick"]) == 0
    records = json.loads((out / "results.json").read_text())
    assert FIELDS <= set(records[0])
    methods = {r["method"] for r in records}
    assert {"noisy", "butterworth", "savgol", "gaussian", "pchip", "spline", "svt", "smoke"} <= methods
    cell = {(r["protocol"], r["motion_type"], r["method"]): r for r in records}
    for motion in ("boxing", "running/jumping", "all"):
        noisy = cell[("snr10", motion, "noisy")]["rmse_cm"]
        assert cell[("snr10", motion, "butterworth")]["rmse_cm"] < 0.5 * noisy
        assert cell[("gap60", motion, "pchip")]["masked_rmse_cm"] > 0
    frames = (149 - 8) + (1855 - 8)  # the two takes without the CMU lead-in
    assert cell[("snr10", "all", "noisy")]["n_windows"] == frames // 120
    table = (out / "results.md").read_text()
    assert "Table 1-2" in table and "Table 3-4" in table and "| butterworth |" in table


@pytest.mark.parametrize("take", ["02_01.bvh", "09_01.bvh", "02_05.bvh.gz", "135_martial-acrnn07.bvh.gz", "05_03.bvh"])
def test_real_motion_is_no_glitch(cmu_dir, take):
    """Walking, running, boxing, a martial-arts kick (13.8 m/s at the toe) and a dance: all scored."""
    positions, fps = take_model_positions(cmu_dir / take)
    assert not evaluate.reference_glitches(positions, fps).any()


def test_the_dance_takes_leg_spin_is_not_scored(cmu_dir):
    """05_05's right leg spins about the hip at up to 86 m/s (frames 312-323): the reference is a
    capture glitch there. Those frames, and only those, go unscored for every method."""
    truth, fps = take_model_positions(cmu_dir / "05_05.bvh.gz")
    glitches = evaluate.reference_glitches(truth, fps)
    assert glitches[312:324].all()
    assert glitches.sum() < 0.15 * len(truth)
    wrong_there = np.where(glitches[:, None, None], truth + 50.0, truth)
    missing = np.zeros(truth.shape[:2], bool)
    cell = evaluate.Cell()
    cell.add(wrong_there, truth, missing, fps, glitches)
    record = cell.record()
    assert record["rmse_cm"] == 0.0 and record["accel_error"] == 0.0
    assert record["rmse_every_frame_cm"] > 10.0 and record["glitch_frames"] == glitches.sum()
