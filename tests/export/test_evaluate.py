"""evaluate.py on a small folder of real takes: records, tables, plots, and sane baselines."""

import json
import os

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
