"""evaluate.py on a small folder of real takes: records, tables, plots, and sane baselines."""

import json
import os

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.contacts import foot_contacts
from model_export import evaluate

FIELDS = {
    "protocol",
    "fps",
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
    "frames",
}


def test_quick_evaluation_writes_results_and_baselines_beat_the_noise(cmu_dir, smoke_onnx, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    for name in ("09_01.bvh", "02_05.bvh.gz"):
        os.symlink(cmu_dir / name, data / name)
    (data / "index.csv").write_text("file,subject,motion_type\n09_01.bvh,09,running/jumping\n02_05.bvh.gz,02,boxing\n")
    out = tmp_path / "out"
    args = ["--data", str(data), "--out", str(out), "--model", str(smoke_onnx), "--quick", "--fps", "120,30"]
    assert evaluate.main(args) == 0
    records = json.loads((out / "results.json").read_text())
    assert FIELDS <= set(records[0])
    methods = {r["method"] for r in records}
    assert {"noisy", "butterworth", "savgol", "gaussian", "pchip", "spline", "svt", "smoke"} <= methods
    assert {r["fps"] for r in records} == {120.0, 30.0}
    cell = {(r["fps"], r["protocol"], r["motion_type"], r["method"]): r for r in records}
    for fps in (120.0, 30.0):
        for motion in ("boxing", "running/jumping", "all"):
            noisy = cell[(fps, "snr10", motion, "noisy")]["rmse_cm"]
            best = min(cell[(fps, "snr10", motion, m)]["rmse_cm"] for m in ("butterworth", "savgol", "gaussian"))
            assert best < (0.5 if fps == 120.0 else 0.6) * noisy, (fps, motion, best, noisy)  # 09_01: 36 frames at 30
            assert cell[(fps, "gap60", motion, "pchip")]["masked_rmse_cm"] > 0
    frames = (149 - 8) + (1855 - 8)  # the two takes without the CMU lead-in
    assert cell[(120.0, "snr10", "all", "noisy")]["frames"] == frames
    assert cell[(30.0, "snr10", "all", "noisy")]["frames"] == sum(-(-(n - 8) // 4) for n in (149, 1855))
    table = (out / "results.md").read_text()
    assert "Table 1-2" in table and "Table 3-4" in table and "| butterworth |" in table


@pytest.mark.parametrize("take", ["02_01.bvh", "09_01.bvh", "02_05.bvh.gz", "135_martial-acrnn07.bvh.gz", "05_03.bvh"])
def test_real_motion_is_no_glitch(cmu_dir, take):
    """Walking, running, boxing, a martial-arts kick (13.8 m/s at the toe) and a dance: all scored."""
    positions, fps = take_model_positions(cmu_dir / take)
    assert not evaluate.reference_glitches(positions, fps).any()


def test_the_dance_takes_leg_spin_is_not_scored(cmu_dir):
    """05_05's right leg spins about the hip at up to 86 m/s (frames 312-323 among others) and stays
    spun between its spins: the reference is a capture glitch there. Those runs of frames go
    unscored for every method, and differences (acceleration, wrist speed) are taken only between
    frames next to each other."""
    truth, fps = take_model_positions(cmu_dir / "05_05.bvh.gz")
    glitches = evaluate.reference_glitches(truth, fps)
    assert glitches[312:324].all() and glitches[480:520].all() and not glitches[:295].any()
    assert glitches.sum() < 0.3 * len(truth)
    # wrong on the glitch frames, and shifted by a different constant after each glitch run:
    # position errors, but no acceleration or speed error inside any scored run
    runs_after = np.cumsum(np.r_[False, np.diff(glitches.astype(int)) == -1])
    shift = (runs_after * 2.0)[:, None, None]
    estimate = np.where(glitches[:, None, None], truth + 50.0, truth + shift)
    missing = np.zeros(truth.shape[:2], bool)
    cell = evaluate.Cell()
    cell.add(estimate, truth, missing, fps, glitches)
    record = cell.record()
    assert runs_after.max() >= 3 and record["rmse_cm"] > 1.0
    assert record["accel_error"] < 1e-6 and abs(record["peak_speed_ratio"] - 1.0) < 1e-9
    assert record["rmse_every_frame_cm"] > 10.0
    assert record["glitch_frames"] == glitches.sum() and record["frames"] == len(truth)
    # scored on every frame, the jumps between runs are acceleration errors
    every = evaluate.Cell()
    every.add(estimate, truth, missing, fps)
    assert every.record()["accel_error"] > 1.0


def test_a_take_that_is_all_glitch_scores_nothing(cmu_dir):
    truth, fps = take_model_positions(cmu_dir / "05_03.bvh")
    cell = evaluate.Cell()
    cell.add(truth + 1.0, truth, np.zeros(truth.shape[:2], bool), fps, np.ones(len(truth), bool))
    record = cell.record()
    assert record["rmse_cm"] is None and record["accel_error"] is None and record["peak_speed_ratio"] is None
    assert record["rmse_every_frame_cm"] == 1.0 and record["glitch_frames"] == len(truth)


def test_foot_scores_count_contacts_skate_and_depth_on_the_scored_frames(cmu_dir):
    """A walk against itself: every contact found (precision and recall 1), the skate its own; a
    cleanup that sinks it 20 cm is 20 cm below the floor less each point's height above it. On 05_05
    the leg spin's frames are neither labelled nor counted."""
    truth, fps = take_model_positions(cmu_dir / "02_01.bvh")
    score = evaluate.ContactScore()
    score.add(truth, truth, fps, np.zeros(len(truth), bool))
    record = score.record()
    assert all(record[f"{foot}_{m}"] == 1.0 for foot in ("left", "right") for m in ("precision", "recall"))
    assert 0.4 * len(truth) < record["left_contact_frames"] < 0.7 * len(truth)
    cell = evaluate.Cell()
    cell.add(truth - np.array([0.0, 20.0, 0.0]), truth, np.zeros(truth.shape[:2], bool), fps)
    out = cell.record()
    assert out["foot_skate_cm"] == pytest.approx(out["reference_skate_cm"]) and out["foot_skate_cm"] < 0.25
    assert 12.0 < out["floor_penetration_cm"] < 20.0  # planted points are 0-13 cm above their floor
    itself = evaluate.Cell()
    itself.add(truth, truth, np.zeros(truth.shape[:2], bool), fps)
    assert itself.record()["floor_penetration_cm"] < 0.2
    dance, fps = take_model_positions(cmu_dir / "05_05.bvh.gz")
    glitches = evaluate.reference_glitches(dance, fps)
    labelled = foot_contacts(evaluate.unglitched(dance, glitches), fps)
    assert glitches.any() and not any(on[glitches].any() for on in labelled.values())
    score = evaluate.ContactScore()
    score.add(dance, dance, fps, glitches)
    hits, false, _missed = score.counts["right"]
    assert hits + false <= (~glitches).sum() and hits == labelled["right"].sum() - _missed


def test_the_report_holds_eld_against_every_peer_and_scores_the_contacts():
    from model_export import report

    def rec(protocol, motion, method, rmse, masked=None):
        return dict(
            protocol=protocol, motion_type=motion, method=method, rmse_cm=rmse, masked_rmse_cm=masked, fps=120.0
        )

    records = [
        rec("jitter1cm", "all", "eld", 0.30),
        rec("jitter1cm", "all", "smoothnet", 0.28),
        rec("jitter1cm", "all", "bra", 5.0),
        rec("gap30", "all", "eld", 0.7, 2.0),
        rec("gap30", "all", "smoothnet", 0.9, 2.6),
        rec("gap30", "all", "kinematic", 0.8, 1.8),
    ]
    lines = report._against_peers(report._index(records), [], ["jitter1cm", "gap30"])
    text = "\n".join(lines)
    assert "| metric | bra | smoothnet | kinematic | eld |" in text  # the peers evaluated, and the kinematic fill
    assert "| jitter1cm | all | rmse | 5.00 | 0.28 | - | 0.30 | 1.07 | no |" in text
    assert "| gap30 | all | rmse | - | 0.90 | 0.80 | 0.70 | 0.87 | yes |" in text
    assert "| gap30 | all | masked | - | 2.60 | 1.80 | 2.00 | 1.11 | no |" in text
    assert "`eld` beats every other model in 1 of 3 cells." in text
    found = dict(protocol="contacts_snr20", fps=30.0, motion_type="walking", method="eld", left_precision=0.99,
                 left_recall=0.95, right_precision=0.97, right_recall=0.89, left_contact_frames=10,
                 right_contact_frames=12)  # fmt: skip
    section = report.contacts_section([found, dict(found, motion_type="dancing")])
    assert "| 30 fps | snr20 | walking | 0.990 / 0.950 | 0.970 / 0.890 | 10, 12 | no |" in section
    assert "| 30 fps | snr20 | dancing | 0.990 / 0.950 | 0.970 / 0.890 | 10, 12 | - |" in section
    assert report.at_source_rate([found]) == [] and report._feet(report._index(records), ["all"], ["gap30"]) == []


def test_fast_motion_kept_is_the_high_percentile_wrist_and_ankle_speed(cmu_dir):
    """A boxing take against itself keeps all of its fast motion (1.0); smoothed over 10 frames it
    keeps less of it, and the measure is the 99.5th percentile, not one fastest frame."""
    from scipy.ndimage import gaussian_filter1d

    truth, fps = take_model_positions(cmu_dir / "02_05.bvh.gz")
    none = np.zeros(truth.shape[:2], bool)
    cells = [evaluate.Cell(), evaluate.Cell(), evaluate.Cell()]
    spiked = truth.copy()
    spiked[500, evaluate.WRISTS[0]] += 30.0  # one frame off: the fastest-frame measure jumps, this one hardly
    for cell, estimate in zip(cells, (truth, gaussian_filter1d(truth, 10.0, axis=0), spiked), strict=True):
        cell.add(estimate, truth, none, fps)
    same, smoothed, one_frame = (c.record() for c in cells)
    assert same["peak_speed_p995_ratio"] == pytest.approx(1.0)
    assert smoothed["peak_speed_p995_ratio"] < 0.8
    assert one_frame["peak_speed_ratio"] > 2.0 and one_frame["peak_speed_p995_ratio"] < 1.1


def test_the_fault_suite_is_scored_through_the_addon_path(cmu_dir):
    """evaluate_faults on a walk and a boxing take at 120 fps with the shipped model: the add-on finds
    at least 95% of each fault kind's faulty joint-frames, repairs them to under a quarter of the
    input's error, and takes no frame of the clean takes for a fault; the report's section shows both
    tables."""
    from eld_blender.inference import load_model
    from model_export import report

    takes = []
    for name, subject, motion in (("02_01.bvh", "02", "walking"), ("02_05.bvh.gz", "02", "boxing")):
        positions, fps = take_model_positions(cmu_dir / name)
        takes.append((name, subject, motion, positions, fps))
    glitches = {name: evaluate.glitches_at_rate(p, 120.0) for name, _s, _m, p, _f in takes}
    records = evaluate.evaluate_faults(takes, 120.0, load_model("eld"), glitches)
    cells = {(r["protocol"], r["motion_type"]): r for r in records}
    for kind in ("flips", "swaps", "jumps"):
        r = cells[(f"faults_{kind}", "all")]
        assert r["faulty"] >= 50 and r["recall"] >= 0.95, (kind, r)
        assert r["rmse_faulty_cm"] < 0.25 * r["noisy_rmse_faulty_cm"], (kind, r)
    clean = cells[("faults_clean", "all")]
    assert clean["false_alarm_frames"] == 0 and clean["frames"] == sum(len(t[3]) for t in takes)
    section = report.faults_section(records)
    assert "| 120 fps | swaps |" in section and "| 120 fps | test | boxing | 0 of 1847 | 0.00% |" in section


def test_the_second_pass_is_scored_outside_the_faults_it_repairs(cmu_dir):
    """05_17 at 30 fps: the first pass under 1 cm of jitter leaves part of the reference's right-foot
    spin, the second pass repairs it, and the evaluation scores the second pass both ways: over
    every frame but the capture glitches (the old column) and also outside its own repairs, which
    leave nothing changed (issue 13's 0.05 cm) and are counted in the frames it leaves out."""
    from eld_blender.core.protocols import PROTOCOLS, positions_at_rate
    from eld_blender.inference import load_model
    from model_export import report

    positions, _ = take_model_positions(cmu_dir / "05_17.bvh.gz")
    glitches = {"05_17.bvh.gz": evaluate.glitches_at_rate(positions, 30.0)}
    takes = [("05_17.bvh.gz", "05", "dancing", positions_at_rate(positions, 30.0), 30.0)]
    jitter = [p for p in PROTOCOLS if p.name == "jitter1cm"]
    models = {"eld": (load_model("eld"), True)}
    records = evaluate.evaluate_rate(takes, 30.0, jitter, evaluate.tuned_params(30.0), models, glitches)
    cell = {(r["protocol"], r["motion_type"], r["method"]): r for r in records}
    every, outside = cell[("second_pass", "all", "eld")], cell[("second_pass", "all", "eld_unrepaired")]
    assert every["rmse_cm"] > 0.1 and outside["rmse_cm"] <= 0.05, (every["rmse_cm"], outside["rmse_cm"])
    repaired = outside["glitch_frames"] - every["glitch_frames"]
    assert 1 <= repaired <= 20 and outside["frames"] == every["frames"] == 259  # every frame at 30 fps
    table = report.rates_section(records + [dict(r, fps=120.0) for r in records])  # the section wants two rates
    row = next(line for line in table.splitlines() if line.startswith("| 30 fps | 0."))
    assert row.endswith(f"| {outside['rmse_cm']:.3f} (dancing {outside['rmse_cm']:.3f}) | {repaired} of "
                        f"{every['frames']} |"), row  # fmt: skip


def test_a_run_converged_only_when_its_last_fifth_of_epochs_stopped_falling():
    """RESULTS' training table says whether each run converged: its validation loss over the last 20%
    of epochs at most 2% below the epoch before them."""
    from model_export import report

    still_falling = [1.0 / (1 + e) for e in range(30)]  # 1/25 to 1/30: 17% down over the last six
    assert report.flat_at_end(still_falling) is False
    flat = [*still_falling[:24], *[still_falling[23] * 0.99] * 6]
    assert report.flat_at_end(flat) is True
    assert report.flat_at_end([0.5, 0.4, 0.395]) is True and report.flat_at_end([0.5, 0.3]) is False
    assert report.flat_at_end([0.5]) is None  # too short to tell
    lines = report._training_time(
        {"bra": dict(config_name="bra", training={"hop": 4}, epoch_seconds=[10, 11, 900], val_losses=flat, steps=99)}
    )
    row = next(line for line in lines if line.startswith("| bra"))
    assert row.split(" | ")[2:7] == ["11.0", "3", "99", f"{flat[-1]:.5f}", "yes (-1.0%; -1.0%)"]  # the median epoch
    rising = [*still_falling[:24], *[still_falling[23] * 1.2] * 6]  # stopped falling: flat, however it rose
    assert report.flat_at_end(rising) is True and report.tail_change(rising) == pytest.approx((0.2, 0.2))


def test_the_report_says_where_the_papers_order_holds():
    """'Against the paper' marks each cell where eld_paper against bra keeps the paper's ELD-below-BRA
    order, and counts them per table."""
    from model_export import report

    records = [
        dict(protocol="snr10", motion_type=motion, method=method, rmse_cm=rmse, ble_cm=1.0, fps=120.0)
        for motion, paper_rmse in (("boxing", 2.0), ("walking", 4.0))
        for method, rmse in (("eld_paper", paper_rmse), ("bra", 3.0), ("eld", 1.5))
    ]
    lines = report._paper_ratios(report._index(records))
    assert "| rmse_snr | boxing | 10 | 0.89 | 0.83 | 0.67 | yes | 0.50 |" in lines
    assert "| rmse_snr | walking | 10 | 0.74 | 0.66 | 1.33 | no | 0.50 |" in lines
    assert "| ble_snr | boxing | 10 | 0.94 | 0.75 | 1.00 | no | 1.00 |" in lines  # equal is not below
    counts = "rmse_snr 1 of 2, ble_snr 0 of 2"
    assert lines[-2] == f"`eld_paper` below `bra` (the paper's ELD below its BRA in every cell): {counts}."


@pytest.mark.parametrize("take, most_cm", [("02_01.bvh", 1.6), ("09_01.bvh", 2.3), ("05_03.bvh", 4.0)])
def test_the_shipped_eld_finds_a_knee_never_seen_nearer_than_the_kinematic_fill(cmu_dir, take, most_cm):
    """The left knee lost throughout a walk, a run and a dance at SNR 20 (the gap-120 protocol),
    through the add-on's path: the shipped model, given the knee bent into place (its knee prior),
    puts it nearer than the tuned kinematic fill (measured 1.22, 1.82, 3.50 cm against 1.51, 2.59,
    4.74; the model before the prior 4.13, 3.44, 4.24)."""
    from eld_blender.core.corruption import add_jitter_snr
    from eld_blender.core.jointset import LEFT_KNEE
    from eld_blender.core.metrics import rmse_cm
    from eld_blender.core.normalize import bone_lengths
    from eld_blender.inference import load_model
    from model_export.baselines import kinematic_fill

    truth = take_model_positions(cmu_dir / take)[0]
    rest = bone_lengths(truth[:1])[0]
    noisy, _ = add_jitter_snr(truth, 20.0, np.random.default_rng(1))
    missing = np.zeros(truth.shape[:2], bool)
    missing[:, LEFT_KNEE] = True
    holed = np.where(missing[..., None], np.nan, noisy)
    cleaned, _, _ = load_model("eld").gated_denoise(holed, missing, rest, fps=120.0)
    tuned = json.loads(evaluate.BASELINES_FILE.read_text())["120"]["gap120"]["kinematic"]  # on the validation subjects
    kinematic = kinematic_fill(holed, rest, **tuned)
    knee = [LEFT_KNEE]
    assert rmse_cm(cleaned[:, knee], truth[:, knee]) < min(most_cm, rmse_cm(kinematic[:, knee], truth[:, knee]))
