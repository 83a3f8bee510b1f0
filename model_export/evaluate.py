"""Evaluate the shipped models and the classical baselines on CMU takes, with the paper's protocols.

    python -m model_export.evaluate --data ../shared/data/cmu --out out/eval [--model PATH ...] [--quick]
    python -m model_export.evaluate --fps 25,50     # other rates (tuned first: --tune --fps 25,50)
    python -m model_export.evaluate --tune          # re-tune the baselines on the validation subjects
    python -m model_export.evaluate --tune --methods kinematic   # only these, the others kept

Every protocol runs at each rate of ``--fps`` (24, 30, 60 and 120 by default; see RATES), and at each
the add-on's path is also run on the clean takes (do no harm) and on its own cleaned output.

Learned models run through ``eld_blender.inference`` (the add-on's own onnxruntime + core path).
Baseline settings come from ``baselines.json`` beside this file, tuned once per rate and protocol
on the validation subjects of the training split, never on the data being evaluated.

Writes ``results.json`` (one record per protocol cell x method), ``results.md`` (tables shaped like
the paper's) and PNG plots (per-frame RMSE as the paper's Fig. 8, a before/after trajectory).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.ndimage import binary_dilation

from eld_blender.core.cleanup import detect_faults, fault_mask
from eld_blender.core.cmu import read_index, take_model_positions
from eld_blender.core.contacts import FOOT_POINTS, contact_frames, foot_contacts, point_floor_cm
from eld_blender.core.jointset import (
    CMU_BVH_JOINT_MAP,
    LEFT_KNEE,
    MODEL_JOINTS,
    MODEL_PARENTS,
    skeleton_model_positions,
)
from eld_blender.core.metrics import contact_slides_cm, floor_depths_cm
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.protocols import (
    FAULT_PROTOCOLS,
    PROTOCOLS,
    SOURCE_FPS,
    Protocol,
    addon_denoise,
    addon_missing,
    clean_rigged,
    decimation,
    positions_at_rate,
    protocol_corruption,
    protocol_faults,
    rigged_case,
    take_seed,
)
from eld_blender.core.skeleton import local_transforms
from eld_blender.inference import load_model, shipped_model_path

from . import baselines
from .data import SPLIT

BASELINES_FILE = Path(__file__).with_name("baselines.json")
#: the learned comparators live beside the offline code; the add-on ships eld and eld_paper
DEFAULT_MODELS = (
    str(Path(__file__).with_name("models") / "bra.onnx"),
    shipped_model_path("eld_paper"),
    str(Path(__file__).with_name("models") / "smoothnet.onnx"),
    shipped_model_path("eld"),
)
WRISTS = [MODEL_JOINTS.index("rHand"), MODEL_JOINTS.index("lHand")]
#: Fast motion kept (issue 19): per wrist and ankle, the 99.5th percentile of its frame-to-frame speed,
#: cleaned over clean, averaged over the four joints and then over takes
PEAK_JOINTS = [*WRISTS, MODEL_JOINTS.index("rFoot"), MODEL_JOINTS.index("lFoot")]
PEAK_PERCENTILE = 99.5
FAST_TYPES = ("boxing", "martial")
#: A reference joint faster than this is a capture glitch, not motion: above every joint of the takes
#: outside the dance set, below the dance takes' leg spins (docs/RESULTS.md, "Frames whose reference
#: is a capture glitch").
GLITCH_SPEED_MPS = 25.0
#: frames either side of a glitch frame that are not scored either (the spin's slow turn-around
#: frames, where the reference is just as wrong)
GLITCH_MARGIN_FRAMES = 3


QUICK = ("snr10", "gap60", "jitter1cm")
#: The rates every protocol runs at (``--fps`` chooses others). CMU captured at 120 fps; a take at a
#: rate that divides 120 is every k-th frame, as a capture at that rate samples the motion, and at
#: any other it is resampled (core.rates.resample). The noise is added after, per frame at that rate;
#: gaps, occlusions and SNR segments keep their lengths in frames.
RATES = (24.0, 30.0, 60.0, 120.0)
#: The protocols the rigged path (corruption baked into bone rotations) is scored on at every rate.
RIGGED_PROTOCOLS = ("snr20", "jitter1cm")
#: The protocols on whose cleaned output foot contacts are found and scored against the clean take's.
CONTACT_PROTOCOLS = ("jitter1cm", "snr20")


#: the add-on's model with Keep Foot Contacts off: its label's suffix
FEET_OFF = "_feet_off"


def rate_key(fps: float) -> str:
    return f"{fps:g}"


def load_takes(data_dir: str, subjects: set[str] | None, quick: bool):
    entries = read_index(data_dir)
    # every .bvh/.bvh.gz under the folder; motion type from index.csv when listed
    listed = {os.path.basename(e.path): e for e in entries}
    names = sorted(p.name for p in Path(data_dir).iterdir() if p.name.endswith((".bvh", ".bvh.gz")))
    takes, seen_types = [], set()
    for name in names:
        entry = listed.get(name)
        subject = entry.subject if entry else name.split("_")[0]
        motion_type = entry.motion_type if entry else "unknown"
        if "martial" in name:
            motion_type = "martial"
        if subjects and subject not in subjects:
            continue
        if quick and motion_type in seen_types:
            continue
        seen_types.add(motion_type)
        positions, fps = take_model_positions(os.path.join(data_dir, name))
        takes.append((name, subject, motion_type, positions, fps))
    return takes


def reference_glitches(
    truth: np.ndarray, fps: float, max_speed_mps: float = GLITCH_SPEED_MPS, margin: int = GLITCH_MARGIN_FRAMES
) -> np.ndarray:
    """(frames,) True where the clean reference itself is a capture glitch: a joint moves faster than
    ``max_speed_mps`` into or out of the frame, or the add-on finds a fault there (Repair Faults
    finds none on a clean take without one: a leg spun and held between its fast steps), and
    ``margin`` frames either side. No method can be right there (the true pose is unknown), so those
    frames are not scored, for every method alike."""
    speed = np.linalg.norm(np.diff(truth, axis=0), axis=-1).max(axis=1) * fps / 100.0
    fast = np.zeros(len(truth), dtype=bool)
    fast[1:] |= speed > max_speed_mps
    fast[:-1] |= speed > max_speed_mps
    found = detect_faults(truth, np.zeros(truth.shape[:2], bool), bone_lengths(truth[:1])[0], fps=fps)
    fast |= fault_mask(found).any(axis=1)
    if margin and fast.any():
        fast = binary_dilation(fast, iterations=margin)
    return fast


def glitches_at_rate(truth: np.ndarray, fps: float) -> np.ndarray:
    """(frames at ``fps``,) the capture glitches of a 120 fps take (``truth``), found at the rate it
    was captured at and carried to the frames of its version at ``fps``: a leg spun over five frames
    at 120 fps is one frame at 24, too brief there for any speed to show what it is."""
    glitches = reference_glitches(truth, SOURCE_FPS)
    if fps == SOURCE_FPS:
        return glitches
    t = np.arange(len(positions_at_rate(truth, fps))) * (SOURCE_FPS / fps)
    return glitches[np.floor(t).astype(int)] | glitches[np.minimum(np.ceil(t).astype(int), len(truth) - 1)]


def run_methods(noisy, missing, fps, rest_lengths, params, models, kind: str):
    """method name -> estimate (frames, joints, 3), for a protocol of ``kind``. A model marked as the
    add-on's own runs as the add-on runs it: detected spikes go in as missing, rest bone lengths are
    enforced after."""
    out = {"noisy": baselines.linear_fill(noisy)}
    for name in baselines.methods_for(kind):
        out[name] = baselines.run_baseline(name, noisy, params.get(name, {}), fps, rest_lengths)
    for label, (denoiser, addon) in models.items():
        if addon:  # with Keep Foot Contacts (the add-on's default), and without it beside
            given = addon_missing(noisy, missing, denoiser, rest_lengths, fps)
            plain, share, level = denoiser.gated_denoise(noisy, given, rest_lengths, enforce_bone_lengths=True, fps=fps)
            out[label] = denoiser.hold_feet(plain, share, rest_lengths, fps, level)
            out[f"{label}{FEET_OFF}"] = plain
        else:
            out[label] = denoiser.denoise(noisy, missing, rest_lengths, enforce_bone_lengths=False, fps=fps)
    return out


def _high_speeds(positions, step) -> np.ndarray:
    """(PEAK_JOINTS,) each joint's PEAK_PERCENTILE frame-to-frame speed over the pairs of frames ``step`` keeps."""
    speeds = np.linalg.norm(np.diff(positions[:, PEAK_JOINTS], axis=0)[step], axis=-1)
    return np.percentile(speeds, PEAK_PERCENTILE, axis=0)


class Cell:
    """Accumulates one (protocol, motion type, method) cell over takes, on the scored frames (those
    whose reference is no capture glitch); the RMSE over every frame is kept beside. A metric with
    nothing to score (every frame a glitch) is None."""

    def __init__(self):
        self.sq = self.n = self.msq = self.mn = self.sq_all = self.n_all = 0.0
        self.ble = self.mpjpe = self.accel = self.frames = self.acc_frames = self.all_frames = 0.0
        self.speed_ratios, self.p995_ratios = [], []
        self.slide = self.slides = self.true_slide = self.depth = self.depths = 0.0

    def add(self, estimate, truth, missing, fps, glitches=None):
        self._add_feet(estimate, truth, fps, glitches)
        diff_all = estimate - truth
        self.sq_all += float(np.sum(diff_all**2))
        self.n_all += diff_all.size
        self.all_frames += len(truth)
        scored = np.ones(len(truth), dtype=bool) if glitches is None else ~glitches
        estimate, truth, missing, diff = estimate[scored], truth[scored], missing[scored], diff_all[scored]
        self.frames += len(truth)
        self.sq += float(np.sum(diff**2))
        self.n += diff.size
        self.msq += float(np.sum(diff[missing] ** 2))
        self.mn += int(missing.sum()) * 3
        parents = MODEL_PARENTS
        err = np.abs(bone_lengths(estimate, parents) - bone_lengths(truth, parents))[:, parents >= 0]
        self.ble += float(np.sum(err))
        self.mpjpe += float(np.sum(np.linalg.norm(diff, axis=-1))) / truth.shape[1]
        # differences only across frames that were next to each other in the take
        step = np.diff(np.flatnonzero(scored)) == 1
        acc = np.diff(estimate, 2, axis=0) - np.diff(truth, 2, axis=0)
        acc = acc[step[1:] & step[:-1]]
        self.accel += float(np.sum(np.linalg.norm(acc, axis=-1))) / truth.shape[1] * fps * fps / 100.0
        self.acc_frames += len(acc)
        if step.any():
            peak = lambda p: np.max(np.linalg.norm(np.diff(p[:, WRISTS], axis=0)[step], axis=-1))  # noqa: E731
            self.speed_ratios.append(float(peak(estimate) / peak(truth)))
            self.p995_ratios.append(float(np.mean(_high_speeds(estimate, step) / _high_speeds(truth, step))))

    def _add_feet(self, estimate, truth, fps, glitches) -> None:
        """Foot skate and floor penetration of ``estimate`` on the clean take's scored contact frames."""
        contacts = contact_frames(unglitched(truth, glitches), fps)
        slides = contact_slides_cm(estimate, contacts, fps)
        self.slide += float(slides.sum())
        self.true_slide += float(contact_slides_cm(truth, contacts, fps).sum())
        self.slides += len(slides)
        depths = floor_depths_cm(estimate, contacts, {j: point_floor_cm(truth[:, j]) for j in contacts})
        self.depth += float(depths.sum())
        self.depths += len(depths)

    def record(self) -> dict:
        def ratio(total, count):
            return float(total / count) if count else None

        return dict(
            rmse_cm=None if not self.n else float(np.sqrt(self.sq / self.n)),
            masked_rmse_cm=float(np.sqrt(self.msq / self.mn)) if self.mn else None,
            ble_cm=ratio(self.ble, self.frames),
            mpjpe_cm=ratio(self.mpjpe, self.frames),
            accel_error=ratio(self.accel, self.acc_frames),
            peak_speed_ratio=float(np.mean(self.speed_ratios)) if self.speed_ratios else None,
            peak_speed_p995_ratio=float(np.mean(self.p995_ratios)) if self.p995_ratios else None,
            foot_skate_cm=ratio(self.slide, self.slides),
            reference_skate_cm=ratio(self.true_slide, self.slides),
            floor_penetration_cm=ratio(self.depth, self.depths),
            n_windows=int(self.all_frames // 120),
            rmse_every_frame_cm=float(np.sqrt(self.sq_all / self.n_all)),
            glitch_frames=int(self.all_frames - self.frames),
            frames=int(self.all_frames),
        )


def unglitched(truth, glitches):
    """The clean take with its capture-glitch frames NaN: no contact is found on or beside them (a
    speed across them is not measured), and its floor and swing speed are those of the rest."""
    return truth if glitches is None else np.where(glitches[:, None, None], np.nan, truth)


class ContactScore:
    """Foot contacts found on a cleaned take against those of its clean take, per foot, over takes,
    on the frames whose reference is no capture glitch."""

    def __init__(self):
        self.counts = {foot: np.zeros(3) for foot in FOOT_POINTS}  # true, false and missed contact frames

    def add(self, truth, estimate, fps, glitches) -> None:
        labelled, detected = foot_contacts(unglitched(truth, glitches), fps), foot_contacts(estimate, fps)
        for foot, counts in self.counts.items():
            on, seen = labelled[foot], detected[foot] & ~glitches
            counts += [np.sum(on & seen), np.sum(~on & seen), np.sum(on & ~seen)]

    def record(self) -> dict:
        out = {}
        for foot, (hit, false, missed) in self.counts.items():
            out[f"{foot}_precision"] = float(hit / (hit + false)) if hit + false else None
            out[f"{foot}_recall"] = float(hit / (hit + missed)) if hit + missed else None
            out[f"{foot}_contact_frames"] = int(hit + missed)
        return out


def _load_models(paths) -> dict:
    models = {}
    for path in paths:
        denoiser = load_model(path)
        models[denoiser.name] = (denoiser, denoiser.name == "eld")  # the add-on's default runs as the add-on does
    return models


def _record(protocol: str, fps: float, group: str, method: str, cell: Cell, p: Protocol | None = None) -> dict:
    return dict(
        protocol=protocol,
        fps=fps,
        snr_db=p.snr_db if p else None,
        gap_frames=p.gap_frames if p else None,
        sigma_cm=p.sigma_cm if p else None,
        motion_type=group,
        method=method,
        **cell.record(),
    )


def evaluate_rate(
    takes, fps: float, protocols, params: dict, models: dict, glitches: dict, figure: list | None = None
) -> list[dict]:
    """Every protocol on the takes at ``fps``, then what the add-on does to clean input (protocol
    ``clean``: the RMSE is the change; ``eld_ungated`` is the model without the jitter gate (and so
    without the hold of Keep Foot Contacts, which takes the gate's share);
    ``eld_unrepaired`` leaves out the frames where the add-on found and repaired a fault too) and to
    its own output of the 1 cm jitter protocol (``second_pass``; ``eld_unrepaired`` there leaves out
    the frames the second pass repaired). ``glitches``: take -> unscored frames."""
    cells: dict[tuple, Cell] = {}
    found: dict[tuple, ContactScore] = {}
    cleaned_once = {}
    for protocol in protocols:
        start = time.time()
        for name, _subject, motion_type, truth, _f in takes:
            noisy, missing = protocol_corruption(truth, protocol, take_seed(name, protocol))
            rest = bone_lengths(truth[:1])[0]
            estimates = run_methods(noisy, missing, fps, rest, params.get(protocol.name, {}), models, protocol.kind)
            for method, estimate in estimates.items():
                for group in (motion_type, "all"):
                    cells.setdefault((protocol.name, group, method), Cell()).add(
                        estimate, truth, missing, fps, glitches[name]
                    )
            if protocol.name == "jitter1cm" and "eld" in estimates:
                cleaned_once[name] = estimates["eld"]
            if protocol.name in CONTACT_PROTOCOLS and "eld" in estimates:
                for group in (motion_type, "all"):
                    found.setdefault((protocol.name, group), ContactScore()).add(
                        truth, estimates["eld"], fps, glitches[name]
                    )
            if figure is not None and not figure and protocol.name == "gap120" and motion_type == "walking":
                figure.append((name, truth, noisy, estimates))
        print(f"  {rate_key(fps)} fps {protocol.name}: {time.time() - start:.1f} s", flush=True)
    if "eld" in models:
        denoiser = models["eld"][0]
        for name, _subject, motion_type, truth, _f in takes:
            rest = bone_lengths(truth[:1])[0]
            none = np.zeros(truth.shape[:2], bool)
            given = addon_missing(truth, none, denoiser, rest, fps)
            kept = addon_denoise(denoiser, truth, given, rest, fps)
            repaired = glitches[name] | given.any(axis=1)
            runs = {
                ("clean", "eld"): (kept, truth, glitches[name]),
                ("clean", "eld_unrepaired"): (kept, truth, repaired),
                ("clean", "eld_ungated"): (addon_denoise(denoiser, truth, given, rest, fps, gate=False), truth, None),
            }
            if name in cleaned_once:
                once = cleaned_once[name]
                again = addon_missing(once, none, denoiser, rest, fps)
                twice = addon_denoise(denoiser, once, again, rest, fps)
                runs[("second_pass", "eld")] = (twice, once, None)
                # a fault the first pass's input hid (a spin under the jitter) found and repaired in the second
                runs[("second_pass", "eld_unrepaired")] = (twice, once, glitches[name] | again.any(axis=1))
            for (protocol, method), (estimate, reference, unscored) in runs.items():
                for group in (motion_type, "all"):
                    cells.setdefault((protocol, group, method), Cell()).add(
                        estimate, reference, none, fps, glitches[name] if unscored is None else unscored
                    )
    by_name = {p.name: p for p in protocols}
    contacts = [
        dict(protocol=f"contacts_{pname}", fps=fps, motion_type=group, method="eld", **score.record())
        for (pname, group), score in found.items()
    ]
    return [
        _record(pname, fps, group, method, cell, by_name.get(pname)) for (pname, group, method), cell in cells.items()
    ] + contacts


def evaluate_faults(takes, fps: float, denoiser, glitches: dict, clean_takes=None) -> list[dict]:
    """The fault suite (core.protocols.FAULT_PROTOCOLS) at ``fps``, through the add-on's path: per
    protocol and motion type the share of the faulty joint-frames (those a fault moved 5 cm or more)
    that went in as missing (recall), and the RMSE on them of the add-on's repair, of linear
    interpolation over what it found, and of the input. Then protocol ``faults_clean``: the frames of
    the clean takes (``clean_takes``, default ``takes``; those whose reference has a capture glitch
    left out) where a fault was found (false alarms). Frames whose reference is a glitch are not scored."""
    sums: dict[tuple, dict] = {}
    for protocol in FAULT_PROTOCOLS:
        for name, _subject, motion_type, truth, _f in takes:
            noisy, missing, faults = protocol_faults(truth, protocol, take_seed(name, protocol))
            rest = bone_lengths(truth[:1])[0]
            given = addon_missing(noisy, missing, denoiser, rest, fps)
            plain, share, level = denoiser.gated_denoise(noisy, given, rest, enforce_bone_lengths=True, fps=fps)
            repaired = denoiser.hold_feet(plain, share, rest, fps, level)
            linear = baselines.linear_fill(np.where(given[..., None], np.nan, noisy))
            scored = faults & ~glitches[name][:, None]
            for group in (motion_type, "all"):
                total = sums.setdefault(
                    (protocol.name, group), dict.fromkeys(("faulty", "found", "eld", "linear", "noisy"), 0.0)
                )
                total["faulty"] += int(scored.sum())
                total["found"] += int((given & scored).sum())
                for method, estimate in (("eld", repaired), ("linear", linear), ("noisy", noisy)):
                    total[method] += float(np.sum((estimate - truth)[scored] ** 2))
    records = []
    for (pname, group), total in sums.items():
        n = 3 * total["faulty"]
        rmse = {m: float(np.sqrt(total[m] / n)) if n else None for m in ("eld", "linear", "noisy")}
        records.append(dict(
            protocol=f"faults_{pname}", fps=fps, motion_type=group, method="eld", faulty=int(total["faulty"]),
            recall=total["found"] / total["faulty"] if total["faulty"] else None, rmse_faulty_cm=rmse["eld"],
            linear_rmse_faulty_cm=rmse["linear"], noisy_rmse_faulty_cm=rmse["noisy"],
        ))  # fmt: skip
    alarms: dict[tuple, list[int]] = {}
    for name, subject, motion_type, truth, _f in clean_takes or takes:
        if glitches[name].any():
            continue
        rest = bone_lengths(truth[:1])[0]
        found = detect_faults(truth, np.zeros(truth.shape[:2], bool), rest, 1.0 / denoiser.body_scale(rest), fps=fps)
        flagged = fault_mask(found).any(axis=1)
        split = "test" if subject in SPLIT["test"] else "train/val"
        for group in (motion_type, "all"):
            counts = alarms.setdefault((split, group), [0, 0])
            counts[0] += int(flagged.sum())
            counts[1] += len(truth)
    records += [
        dict(protocol="faults_clean", fps=fps, motion_type=group, split=split, method="eld", false_alarm_frames=k,
             frames=n, false_alarm_share=k / n)
        for (split, group), (k, n) in alarms.items()
    ]  # fmt: skip
    return records


#: Issue 19's fast-motion check: these protocols ("clean": the take as captured) on the fast takes
#: of every subject (boxing, 02; martial arts, 135, a training subject)
FAST_PROTOCOLS = ("clean", "jitter1cm", "snr20")


def evaluate_fast(takes, fps: float, denoiser, glitches: dict) -> list[dict]:
    """The 99.5th-percentile wrist and ankle speed the add-on keeps (cleaned / clean) on the fast
    takes (FAST_TYPES) at ``fps``, clean and under FAST_PROTOCOLS, with the input's beside it."""
    by_name = {p.name: p for p in PROTOCOLS}
    cells: dict[tuple, Cell] = {}
    for name, _subject, motion_type, truth, _f in takes:
        if motion_type not in FAST_TYPES:
            continue
        rest = bone_lengths(truth[:1])[0]
        for pname in FAST_PROTOCOLS:
            if pname == "clean":
                noisy, missing = truth, np.zeros(truth.shape[:2], bool)
            else:
                noisy, missing = protocol_corruption(truth, by_name[pname], take_seed(name, by_name[pname]))
            given = addon_missing(noisy, missing, denoiser, rest, fps)
            for method, estimate in (("noisy", noisy), ("eld", addon_denoise(denoiser, noisy, given, rest, fps))):
                for group in (motion_type, "all"):
                    cells.setdefault((f"fast_{pname}", group, method), Cell()).add(
                        estimate, truth, missing, fps, glitches[name]
                    )
    return [_record(pname, fps, group, method, cell) for (pname, group, method), cell in cells.items()]


def evaluate_rigged(paths, fps: float, params: dict, denoiser, glitches: dict) -> list[dict]:
    """The rigged path (the corruption baked into bone rotations, as a user's armature has it) at
    ``fps``: the noisy rig's joints, the tuned classical filters on them, and the add-on's cleanup.
    ``glitches``: take name -> unscored frames."""
    cells: dict[tuple, Cell] = {}
    protocols = [p for p in PROTOCOLS if p.name in RIGGED_PROTOCOLS]
    for protocol in protocols:
        for path, motion_type in paths:
            case = rigged_case(path, protocol, fps=fps)
            translations, rotations = local_transforms(case.noisy)
            noisy = skeleton_model_positions(case.noisy.skeleton, rotations, translations, CMU_BVH_JOINT_MAP)
            estimates = {"noisy": noisy, "eld": clean_rigged(case, denoiser)}
            for name in baselines.methods_for(protocol.kind):
                if name in params.get(protocol.name, {}):
                    estimates[name] = baselines.run_baseline(
                        name, noisy, params[protocol.name][name], fps, case.rest_lengths
                    )
            for method, estimate in estimates.items():
                for group in (motion_type, "all"):
                    cells.setdefault((f"rigged_{protocol.name}", group, method), Cell()).add(
                        estimate, case.truth, case.missing, fps, glitches[Path(path).name]
                    )
    return [_record(pname, fps, group, method, cell) for (pname, group, method), cell in cells.items()]


def tuned_params(fps: float) -> dict:
    params = json.loads(BASELINES_FILE.read_text()) if BASELINES_FILE.exists() else {}
    if rate_key(fps) not in params:
        raise SystemExit(f"no baselines tuned at {rate_key(fps)} fps in {BASELINES_FILE}: run --tune --fps {fps:g}")
    return params[rate_key(fps)]


def evaluate(args) -> list[dict]:
    rates = [float(v) for v in args.fps.split(",")]
    params = {fps: tuned_params(fps) for fps in rates}
    models = _load_models(args.model or [p for p in DEFAULT_MODELS if os.path.exists(p)])
    subjects = set(args.subjects.split(",")) if args.subjects else None
    takes = load_takes(args.data, subjects, args.quick)
    protocols = [p for p in PROTOCOLS if not args.quick or p.name in QUICK]
    print(
        f"{len(takes)} takes, {sum(len(t[3]) for t in takes)} frames at 120 fps; rates {rates}; methods: "
        f"{['noisy', *baselines.METHODS, *models]}",
        flush=True,
    )
    records, figure = [], []
    rigged_paths = [(Path(args.data) / name, motion_type) for name, _s, motion_type, _p, _f in takes]
    every = takes if args.quick else load_takes(args.data, None, False)  # false alarms: every subject's clean takes
    for fps in rates:
        at_rate = [(n, s, m, positions_at_rate(p, fps), fps) for n, s, m, p, _f in takes]
        glitches = {n: glitches_at_rate(p, fps) for n, _s, _m, p, _f in every}
        figure_or_none = figure if fps == SOURCE_FPS else None
        records += evaluate_rate(at_rate, fps, protocols, params[fps], models, glitches, figure_or_none)
        if "eld" in models:
            start = time.time()
            clean = [(n, s, m, positions_at_rate(p, fps), fps) for n, s, m, p, _f in every]
            records += evaluate_faults(at_rate, fps, models["eld"][0], glitches, clean)
            records += evaluate_fast(clean, fps, models["eld"][0], glitches)
            print(f"  {rate_key(fps)} fps faults and fast motion: {time.time() - start:.1f} s", flush=True)
        if "eld" in models and decimation(fps) and not args.quick:
            start = time.time()
            records += evaluate_rigged(rigged_paths, fps, params[fps], models["eld"][0], glitches)
            print(f"  {rate_key(fps)} fps rigged: {time.time() - start:.1f} s", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(records, indent=1))
    at_source = [r for r in records if r["fps"] == SOURCE_FPS] or records
    (out / "results.md").write_text(markdown(at_source, protocols))
    if figure:
        plots(figure[0], out)
    print(f"wrote {out / 'results.json'}, {out / 'results.md'}")
    return records


def markdown(records: list[dict], protocols: list[Protocol]) -> str:
    index = {(r["protocol"], r["motion_type"], r["method"]): r for r in records}
    types = sorted({r["motion_type"] for r in records} - {"all"}) + ["all"]
    methods = list(dict.fromkeys(r["method"] for r in records))
    lines = [
        "# Evaluation results",
        "",
        "RMSE (eq. 5) and BLE (eq. 6) in cm; lower is better. Best learned/classical per column in bold.",
        "",
    ]
    groups = [
        ("Table 1-2: jitter at SNR (dB)", [p for p in protocols if p.kind == "snr"]),
        ("Table 3-4: left-knee (lShin) gap of N frames at SNR 20", [p for p in protocols if p.kind == "gap"]),
        ("Realistic corruptions", [p for p in protocols if p.kind in ("jitter_cm", "spikes", "occlusion")]),
    ]
    for metric in ("rmse_cm", "ble_cm", "masked_rmse_cm"):
        for title, group in groups:
            if not group or (metric == "masked_rmse_cm" and title.startswith("Table 1")):
                continue
            lines += [f"## {title}: {metric}", ""]
            header = "| method | " + " | ".join(f"{t} {p.name}" for t in types for p in group) + " |"
            lines += [header, "|" + "---|" * (1 + len(types) * len(group))]
            best = {}
            for t in types:
                for p in group:
                    vals = [
                        index[(p.name, t, m)][metric]
                        for m in methods
                        if (p.name, t, m) in index and index[(p.name, t, m)][metric] is not None and m != "noisy"
                    ]
                    best[(t, p.name)] = min(vals) if vals else None
            for m in methods:
                row = []
                for t in types:
                    for p in group:
                        r = index.get((p.name, t, m))
                        v = None if r is None else r[metric]
                        cell = "-" if v is None else f"{v:.2f}"
                        row.append(f"**{cell}**" if v is not None and v == best[(t, p.name)] else cell)
                lines.append(f"| {m} | " + " | ".join(row) + " |")
            lines.append("")
    fast = [r for r in records if r["motion_type"] in FAST_TYPES and r["protocol"] in ("snr20", "jitter1cm")]
    if fast:
        lines += [
            "## Fast motion kept: peak wrist speed, cleaned / clean",
            "",
            "| protocol | motion | method | ratio |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['protocol']} | {r['motion_type']} | {r['method']} | {r['peak_speed_ratio']:.3f} |" for r in fast
        ]
    return "\n".join(lines) + "\n"


def plots(case, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name, truth, noisy, estimates = case
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    for method in ("noisy", "butterworth", "pchip", "svt", "bra", "eld_paper", "eld"):
        if method in estimates:
            per_frame = np.sqrt(np.mean((estimates[method] - truth) ** 2, axis=(1, 2)))
            ax.plot(per_frame, lw=1.0, label=method)
    ax.set(
        title=f"RMSE per frame, {name}, left knee missing 120 of every 120 frames... (gap 120, SNR 20)",
        xlabel="frame",
        ylabel="RMSE (cm)",
    )
    ax.legend(ncol=4)
    fig.savefig(out / "fig8_rmse_per_frame_gap120.png", dpi=100)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    k = LEFT_KNEE
    ax.plot(noisy[:, k, 1], color="tab:red", lw=0.8, label="input (gap = missing)")
    for method in ("pchip", "eld"):
        if method in estimates:
            ax.plot(estimates[method][:, k, 1], lw=1.2, label=method)
    ax.plot(truth[:, k, 1], color="black", ls="--", lw=1.0, label="clean")
    ax.set(title=f"Left knee height, {name} (gap 120, SNR 20)", xlabel="frame", ylabel="height (cm)")
    ax.legend()
    fig.savefig(out / "trajectory_before_after.png", dpi=100)
    plt.close(fig)


def tune(args) -> dict:
    """Grid-search each baseline per protocol and rate on the validation subjects; save to baselines.json."""
    takes = load_takes(args.data, set(SPLIT["val"]), quick=False)
    print(f"tuning on {len(takes)} validation takes of subjects {SPLIT['val']}", flush=True)
    saved = json.loads(BASELINES_FILE.read_text()) if BASELINES_FILE.exists() else {}
    result = {key: value for key, value in saved.items() if key not in {p.name for p in PROTOCOLS}}  # per rate
    only = set(args.methods.split(",")) if args.methods else None
    if only and only - set(baselines.METHODS):
        raise SystemExit(f"--methods: no baseline {', '.join(sorted(only - set(baselines.METHODS)))}")
    for fps in [float(v) for v in args.fps.split(",")]:
        if only and rate_key(fps) not in saved:
            raise SystemExit(
                f"--methods keeps the other baselines' choices, and none are saved at {fps:g} fps: tune all"
            )
        at_rate = [(n, s, m, positions_at_rate(p, fps), fps) for n, s, m, p, _f in takes]
        glitches = {n: glitches_at_rate(p, fps) for n, _s, _m, p, _f in takes}
        result[rate_key(fps)] = tune_rate(at_rate, fps, glitches, only, saved.get(rate_key(fps), {}))
        BASELINES_FILE.write_text(json.dumps(result, indent=1) + "\n")
    return result


def tune_rate(takes, fps: float, glitches: dict, only: set[str] | None = None, saved: dict | None = None) -> dict:
    """Per protocol, each baseline's best grid value at ``fps``; with ``only``, just those baselines
    are searched and the others keep their ``saved`` choice."""
    result, saved = {}, saved or {}
    scored = {name: ~unscored for name, unscored in glitches.items()}
    for protocol in PROTOCOLS:
        result[protocol.name] = {}
        corrupted = [(protocol_corruption(t[3], protocol, take_seed(t[0], protocol)), t) for t in takes]
        rests = {t[0]: bone_lengths(t[3][:1])[0] for t in takes}
        for name in baselines.methods_for(protocol.kind):
            grid = baselines.METHODS[name][1]
            if only and name not in only:  # kept as saved
                if name in saved.get(protocol.name, {}):
                    result[protocol.name][name] = saved[protocol.name][name]
                continue
            if not grid:
                continue
            ((key, values),) = grid.items()
            if name == "butterworth":  # a low-pass cutoff must lie below the Nyquist rate
                values = [v for v in values if v < 0.45 * fps]
            scores = []
            for value in values:
                sq = n = 0.0
                for (noisy, _missing), (take, _s, _m, truth, _f) in corrupted:
                    est = baselines.run_baseline(name, noisy, {key: value}, fps, rests[take])
                    sq += float(np.sum((est - truth)[scored[take]] ** 2))
                    n += truth[scored[take]].size
                scores.append(np.sqrt(sq / n))
            result[protocol.name][name] = {key: values[int(np.argmin(scores))]}
        print(f"  {rate_key(fps)} fps {protocol.name}: {result[protocol.name]}", flush=True)
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
    parser.add_argument("--out", default="out/eval")
    parser.add_argument("--model", action="append", help="an .onnx model (repeat); default: the shipped ones")
    parser.add_argument("--subjects", default=None, help="comma-separated subjects to evaluate (default: all)")
    parser.add_argument("--quick", action="store_true", help="one take per motion type, three protocols")
    parser.add_argument("--tune", action="store_true", help="re-tune the baselines on the validation subjects")
    parser.add_argument("--methods", default=None, help="with --tune: only these baselines (the others keep theirs)")
    parser.add_argument(
        "--fps", default=",".join(rate_key(r) for r in RATES), help="comma-separated rates (default: %(default)s)"
    )
    args = parser.parse_args(argv)
    if args.methods and not args.tune:
        parser.error("--methods goes with --tune")
    if args.tune:
        tune(args)
        return 0
    evaluate(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["RATES", "evaluate", "glitches_at_rate", "main", "tune"]
