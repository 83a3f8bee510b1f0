"""Evaluate the shipped models and the classical baselines on CMU takes, with the paper's protocols.

    python -m model_export.evaluate --data ../shared/data/cmu --out out/eval [--model PATH ...] [--quick]
    python -m model_export.evaluate --tune          # re-tune the baselines on the validation subjects

Learned models run through ``eld_blender.inference`` (the add-on's own onnxruntime + core path).
Baseline settings come from ``baselines.json`` beside this file, tuned once per protocol on the
validation subjects of the training split, never on the data being evaluated.

Writes ``results.json`` (one record per protocol cell x method), ``results.md`` (tables shaped like
the paper's) and PNG plots (per-frame RMSE as the paper's Fig. 8, a before/after trajectory).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import binary_dilation

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cleanup import detect_faults
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES, read_index, take_model_positions
from eld_blender.core.corruption import add_jitter_cm, add_jitter_snr, add_spikes, gap_mask, random_occlusion_mask
from eld_blender.core.geometry import motion_from_pose, solve_pose
from eld_blender.core.jointset import (
    CMU_BVH_JOINT_MAP,
    LEFT_KNEE,
    MODEL_JOINTS,
    MODEL_PARENTS,
    motion_model_positions,
    rest_model_positions,
    skeleton_model_positions,
)
from eld_blender.core.normalize import bone_lengths, rest_bone_lengths
from eld_blender.core.skeleton import Motion, local_transforms
from eld_blender.inference import load_model, shipped_model_path

from . import baselines
from .data import SPLIT

BASELINES_FILE = Path(__file__).with_name("baselines.json")
#: the learned comparator lives beside the offline code; the add-on ships eld and eld_paper
DEFAULT_MODELS = (
    str(Path(__file__).with_name("models") / "bra.onnx"),
    shipped_model_path("eld_paper"),
    shipped_model_path("eld"),
)
WRISTS = [MODEL_JOINTS.index("rHand"), MODEL_JOINTS.index("lHand")]
FAST_TYPES = ("boxing", "martial")
#: A reference joint faster than this is a capture glitch, not motion. In the 45 takes outside the
#: dance set the fastest joint moves at 20.8 m/s (a toe in 09_12), a martial-arts kick at 13.8;
#: eight of the 15 dance takes of subject 05 spin the right leg about the hip at up to 107 m/s.
GLITCH_SPEED_MPS = 25.0
#: frames either side of a glitch frame that are not scored either (the spin's slow turn-around
#: frames, where the reference is just as wrong)
GLITCH_MARGIN_FRAMES = 3


@dataclass(frozen=True)
class Protocol:
    name: str
    kind: str  # snr | gap | jitter_cm | spikes | occlusion
    snr_db: float | None = None
    gap_frames: int | None = None
    sigma_cm: float | None = None


PROTOCOLS = [
    Protocol("snr1", "snr", snr_db=1.0),
    Protocol("snr10", "snr", snr_db=10.0),
    Protocol("snr20", "snr", snr_db=20.0),
    Protocol("gap30", "gap", snr_db=20.0, gap_frames=30),
    Protocol("gap60", "gap", snr_db=20.0, gap_frames=60),
    Protocol("gap120", "gap", snr_db=20.0, gap_frames=120),
    Protocol("jitter1cm", "jitter_cm", sigma_cm=1.0),
    Protocol("spikes", "spikes", sigma_cm=0.5),
    Protocol("occlusion", "occlusion", sigma_cm=0.5),
]
QUICK = ("snr10", "gap60", "jitter1cm")


def corrupt(positions: np.ndarray, protocol: Protocol, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    n_frames, n_joints = positions.shape[:2]
    missing = np.zeros((n_frames, n_joints), bool)
    if protocol.snr_db is not None:
        noisy, _ = add_jitter_snr(positions, protocol.snr_db, rng)
    else:
        noisy = add_jitter_cm(positions, protocol.sigma_cm, rng)
    if protocol.kind == "gap":
        missing = gap_mask(n_frames, n_joints, LEFT_KNEE, protocol.gap_frames, rng)
    elif protocol.kind == "spikes":
        noisy, _ = add_spikes(noisy, rng, rate=0.005, magnitude_cm=20.0)
    elif protocol.kind == "occlusion":
        missing = random_occlusion_mask(n_frames, n_joints, rng, 2.0, 5, 60)
    return np.where(missing[..., None], np.nan, noisy), missing


@dataclass
class RiggedCase:
    """A take whose corruption is baked into the rig, as a user's armature has it: the corrupted
    joints solved into bone rotations (bones stay rigid), missing joints held where last seen."""

    clean: Motion
    noisy: Motion
    truth: np.ndarray  # (frames, 22, 3) cm, the clean take's joints
    missing: np.ndarray  # (frames, 22)
    rest_lengths: np.ndarray  # (22,) the rig's rest bone lengths, cm


def rigged_case(path: str | os.PathLike, protocol: Protocol, seed: int | None = None) -> RiggedCase:
    clean = read_bvh(path).frames(CMU_LEAD_IN_FRAMES)
    truth = motion_model_positions(clean)
    seed = take_seed(Path(path).name, protocol) if seed is None else seed
    noisy, missing = corrupt(truth, protocol, seed)
    seen = np.where(missing, 0, np.arange(len(noisy))[:, None])  # hold each lost joint at its last place
    held = noisy[np.maximum.accumulate(seen, axis=0), np.arange(noisy.shape[1])[None]]
    held = np.where(np.isfinite(held), held, truth[:1])  # lost from the first frame: the first clean frame
    translations, rotations = local_transforms(clean)
    resolved = CMU_BVH_JOINT_MAP.resolve(clean.skeleton.joint_names)
    noisy_motion = motion_from_pose(clean, *solve_pose(clean.skeleton, rotations, translations, held, resolved))
    rest = rest_bone_lengths(rest_model_positions(clean.skeleton, CMU_BVH_JOINT_MAP))
    return RiggedCase(clean, noisy_motion, truth, missing, rest)


def clean_rigged(case: RiggedCase, denoiser) -> np.ndarray:
    """What the add-on does to such a take, without Blender: joints -> model -> rest bone lengths ->
    rotations solved from the noisy pose -> joints (frames, 22, 3) cm."""
    translations, rotations = local_transforms(case.noisy)
    positions = skeleton_model_positions(case.noisy.skeleton, rotations, translations, CMU_BVH_JOINT_MAP)
    missing = addon_missing(positions, case.missing, denoiser, case.rest_lengths, check_bone_lengths=True)
    cleaned = denoiser.denoise(positions, missing, case.rest_lengths, enforce_bone_lengths=True)
    resolved = CMU_BVH_JOINT_MAP.resolve(case.noisy.skeleton.joint_names)
    new_rot, new_trans = solve_pose(case.noisy.skeleton, rotations, translations, cleaned, resolved)
    return skeleton_model_positions(case.noisy.skeleton, new_rot, new_trans, CMU_BVH_JOINT_MAP)


def take_seed(name: str, protocol: Protocol) -> int:
    return zlib.crc32(f"{name}/{protocol.name}".encode())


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
    ``max_speed_mps`` into or out of the frame, and ``margin`` frames either side. No method can be
    right there (the true pose is unknown), so those frames are not scored, for every method alike."""
    speed = np.linalg.norm(np.diff(truth, axis=0), axis=-1).max(axis=1) * fps / 100.0
    fast = np.zeros(len(truth), dtype=bool)
    fast[1:] |= speed > max_speed_mps
    fast[:-1] |= speed > max_speed_mps
    if margin and fast.any():
        fast = binary_dilation(fast, iterations=margin)
    return fast


def addon_missing(positions, missing, denoiser, rest_lengths, check_bone_lengths=False) -> np.ndarray:
    """What the add-on hands its model as missing (Fill Gaps, on by default): the lost joints and
    the spikes it detects. Its other check, bones off their rest length by 10%, is for rigs (where
    bones are rigid unless translation keys stretch them): a rigged take turns it on, and the
    protocols leave it out, since they jitter free joint positions and every short bone would fail it."""
    cm_per_unit = 1.0 / denoiser.body_scale(rest_lengths)
    spikes, stretched = detect_faults(
        positions, missing, rest_lengths, cm_per_unit, check_bone_lengths=check_bone_lengths
    )
    return missing | spikes | stretched


def run_methods(noisy, missing, fps, rest_lengths, params, models):
    """method name -> estimate (frames, joints, 3). A model marked as the add-on's own runs as the
    add-on runs it: detected spikes go in as missing, rest bone lengths are enforced after."""
    out = {"noisy": baselines.linear_fill(noisy)}
    for name, (function, _) in baselines.METHODS.items():
        out[name] = (
            function(noisy, **params.get(name, {}))
            if name != "butterworth"
            else function(noisy, fps=fps, **params.get(name, {}))
        )
    for label, (denoiser, addon) in models.items():
        given = addon_missing(noisy, missing, denoiser, rest_lengths) if addon else missing
        out[label] = denoiser.denoise(noisy, given, rest_lengths, enforce_bone_lengths=addon)
    return out


class Cell:
    """Accumulates one (protocol, motion type, method) cell over takes, on the scored frames (those
    whose reference is no capture glitch); the RMSE over every frame is kept beside. A metric with
    nothing to score (every frame a glitch) is None."""

    def __init__(self):
        self.sq = self.n = self.msq = self.mn = self.sq_all = self.n_all = 0.0
        self.ble = self.mpjpe = self.accel = self.frames = self.acc_frames = self.all_frames = 0.0
        self.speed_ratios = []

    def add(self, estimate, truth, missing, fps, glitches=None):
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
            n_windows=int(self.all_frames // 120),
            rmse_every_frame_cm=float(np.sqrt(self.sq_all / self.n_all)),
            glitch_frames=int(self.all_frames - self.frames),
            frames=int(self.all_frames),
        )


def evaluate(args) -> list[dict]:
    params = json.loads(BASELINES_FILE.read_text()) if BASELINES_FILE.exists() else {}
    if not params:
        raise SystemExit(f"{BASELINES_FILE} is missing: run with --tune first")
    model_paths = args.model or [p for p in DEFAULT_MODELS if os.path.exists(p)]
    models = {}
    for path in model_paths:
        denoiser = load_model(path)
        models[denoiser.name] = (denoiser, denoiser.name == "eld")  # the add-on's default runs as the add-on does
    subjects = set(args.subjects.split(",")) if args.subjects else None
    takes = load_takes(args.data, subjects, args.quick)
    protocols = [p for p in PROTOCOLS if not args.quick or p.name in QUICK]
    print(
        f"{len(takes)} takes, {sum(len(t[3]) for t in takes)} frames; methods: "
        f"{['noisy', *baselines.METHODS, *models]}",
        flush=True,
    )
    cells: dict[tuple, Cell] = {}
    figure_case = None
    glitches = {name: reference_glitches(truth, fps) for name, _s, _m, truth, fps in takes}
    for protocol in protocols:
        start = time.time()
        for name, _subject, motion_type, truth, fps in takes:
            noisy, missing = corrupt(truth, protocol, take_seed(name, protocol))
            rest = bone_lengths(truth[:1])[0]
            estimates = run_methods(noisy, missing, fps, rest, params.get(protocol.name, {}), models)
            for method, estimate in estimates.items():
                for group in (motion_type, "all"):
                    cell = cells.setdefault((protocol.name, group, method), Cell())
                    cell.add(estimate, truth, missing, fps, glitches[name])
            if protocol.name == "gap120" and figure_case is None and motion_type == "walking":
                figure_case = (name, truth, noisy, estimates)
        print(f"  {protocol.name}: {time.time() - start:.1f} s", flush=True)
    by_name = {p.name: p for p in protocols}
    records = []
    for (pname, group, method), cell in cells.items():
        p = by_name[pname]
        records.append(
            dict(
                protocol=pname,
                snr_db=p.snr_db,
                gap_frames=p.gap_frames,
                sigma_cm=p.sigma_cm,
                motion_type=group,
                method=method,
                **cell.record(),
            )
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(records, indent=1))
    (out / "results.md").write_text(markdown(records, protocols))
    if figure_case is not None:
        plots(figure_case, out)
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
    """Grid-search each baseline per protocol on the validation subjects; save to baselines.json."""
    takes = load_takes(args.data, set(SPLIT["val"]), quick=False)
    print(f"tuning on {len(takes)} validation takes of subjects {SPLIT['val']}", flush=True)
    result = {}
    scored = {t[0]: ~reference_glitches(t[3], t[4]) for t in takes}
    for protocol in PROTOCOLS:
        result[protocol.name] = {}
        corrupted = [(corrupt(t[3], protocol, take_seed(t[0], protocol)), t) for t in takes]
        for name, (function, grid) in baselines.METHODS.items():
            if not grid:
                continue
            ((key, values),) = grid.items()
            scores = []
            for value in values:
                sq = n = 0.0
                for (noisy, _missing), (take, _s, _m, truth, fps) in corrupted:
                    kwargs = {key: value, **({"fps": fps} if name == "butterworth" else {})}
                    est = function(noisy, **kwargs)
                    sq += float(np.sum((est - truth)[scored[take]] ** 2))
                    n += truth[scored[take]].size
                scores.append(np.sqrt(sq / n))
            result[protocol.name][name] = {key: values[int(np.argmin(scores))]}
        print(f"  {protocol.name}: {result[protocol.name]}", flush=True)
    BASELINES_FILE.write_text(json.dumps(result, indent=1) + "\n")
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
    parser.add_argument("--out", default="out/eval")
    parser.add_argument("--model", action="append", help="an .onnx model (repeat); default: the shipped ones")
    parser.add_argument("--subjects", default=None, help="comma-separated subjects to evaluate (default: all)")
    parser.add_argument("--quick", action="store_true", help="one take per motion type, three protocols")
    parser.add_argument("--tune", action="store_true", help="re-tune the baselines on the validation subjects")
    args = parser.parse_args(argv)
    if args.tune:
        tune(args)
        return 0
    evaluate(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["PROTOCOLS", "Protocol", "corrupt", "evaluate", "main", "tune"]
