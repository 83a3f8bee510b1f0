"""Choose the foot-contact limits (eld_blender/core/contacts.py) and the hold of Keep Foot Contacts
(eld_blender/core/feet.py) on the training and validation subjects.

    python -m model_export.tune_contacts [--data ../shared/data/cmu] [--hold | --floor]

Contacts are labelled on each clean take and found on the shipped `eld`'s cleanup of it (feet not
held) with 1 cm jitter and at SNR 20, at 120 and 30 fps. Each setting of the grid is scored by its
worst precision or recall over feet, rates, protocols and the motion types of the target (walking,
running/jumping, everyday); the best wins, ties going to the first in grid order.

``--hold`` chooses each rate band's hold (feet.HOLDS) on the same cleanups, of every motion type, at
the band's rates (HOLD_RATES): the foot skate on the clean take's contacts and the RMSE over every
joint. A setting is allowed if its RMSE is at most 1.01x the cleanup's without a hold in every cell
(motion type, rate, protocol), the protocols being 1 cm jitter, SNR 20, spikes and occlusions; of
those and "not held", the lowest mean skate over the (rate, protocol) cells of 1 cm jitter and SNR
20, the motion types pooled, wins; ties go to the first (not held, then grid order).
``--floor`` chooses, by the same rule on the same cleanups, only how the shipped holds' planted speed
floor rises with the take's estimated jitter (FLOOR_PER_JITTER), the rest of each hold kept.
The test subjects are not read.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from eld_blender.core.cmu import read_index, take_model_positions
from eld_blender.core.contacts import CONTACTS, contact_frames, foot_contacts
from eld_blender.core.feet import HOLDS, HoldSettings, hold_feet, planted
from eld_blender.core.metrics import contact_slides_cm
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.protocols import (
    PROTOCOLS,
    addon_missing,
    positions_at_rate,
    protocol_corruption,
    take_seed,
)
from eld_blender.core.rates import UPSAMPLE_BELOW_FPS
from eld_blender.inference import load_model

from .data import SPLIT

MOTIONS = ("walking", "running/jumping", "everyday")
RATES = (120.0, 30.0)
PROTOCOL_NAMES = ("jitter1cm", "snr20")
#: the hold is scored on PROTOCOL_NAMES' skate and must keep the RMSE of these
HOLD_PROTOCOLS = (*PROTOCOL_NAMES, "spikes", "occlusion")
GRID = dict(
    height_on_cm=(8.0, 10.0, 12.0),
    height_gap_cm=(3.0, 5.0),  # height_off_cm = height_on_cm + this
    still_on=(0.1, 0.15, 0.2),  # still_off = 2 x still_on
    still_floor_cm_s=(20.0, 30.0),
    min_span_s=(0.1, 0.15),
)


HOLD_GRID = dict(
    reach_s=(0.05, 0.1, 0.2, 0.4, None),  # None: one line through the whole span
    still_on=(0.02, 0.05, 0.1),  # feet.planted: still_off = 1.5 x still_on
    still_floor_cm_s=(5.0, 10.0),
    blend_s=(0.05, 0.1),
)
#: ``--floor``: the planted speed floor per cm of the take's estimated jitter (feet.HoldSettings), tried
#: on each band's shipped hold, the rest of it kept
FLOOR_PER_JITTER = (0.0, 5.0, 10.0, 20.0, 30.0, 40.0)
#: each band of HOLDS is chosen on these rates
HOLD_RATES = {UPSAMPLE_BELOW_FPS: (24.0, 30.0), float("inf"): (60.0, 120.0)}


def cleaned_takes(
    data_dir: str, motions=MOTIONS, rates=RATES, names=PROTOCOL_NAMES
) -> list[tuple[str, float, np.ndarray, list[np.ndarray], list[tuple[float, float]], float]]:
    """(motion type, rate, clean take, [eld's cleanup of each protocol of ``names``, feet not held],
    [(the share of the model's correction each took, the take's estimated jitter in cm)], cm per
    unit) for the training and validation
    takes of ``motions`` (None: every motion type) at ``rates``, cleaned as the add-on cleans."""
    denoiser = load_model("eld")
    protocols = {p.name: p for p in PROTOCOLS}
    out = []
    for entry in read_index(data_dir):
        if entry.subject not in SPLIT["train"] + SPLIT["val"] or (motions and entry.motion_type not in motions):
            continue
        positions, _ = take_model_positions(entry.path)
        name, rest = Path(entry.path).name, bone_lengths(positions[:1])[0]
        for fps in rates:
            truth = positions_at_rate(positions, fps)
            cleaned, shares = [], []
            for protocol in (protocols[n] for n in names):
                noisy, missing = protocol_corruption(truth, protocol, take_seed(name, protocol))
                given = addon_missing(noisy, missing, denoiser, rest, fps)
                plain, share, level = denoiser.gated_denoise(noisy, given, rest, enforce_bone_lengths=True, fps=fps)
                cleaned.append(plain)
                shares.append((share, level))
            out.append((entry.motion_type, fps, truth, cleaned, shares, 1.0 / denoiser.body_scale(rest)))
    return out


def worst_score(takes, settings) -> tuple[float, tuple]:
    """(the worst precision or recall, the cell it is in) over motion types, rates, protocols and feet."""
    counts: dict[tuple, np.ndarray] = {}
    for motion, fps, truth, cleaned, *_ in takes:
        labelled = foot_contacts(truth, fps, settings)
        for name, estimate in zip(PROTOCOL_NAMES, cleaned, strict=True):
            found = foot_contacts(estimate, fps, settings)
            for foot, on in labelled.items():
                cell = counts.setdefault((motion, fps, name, foot), np.zeros(3))
                cell += [np.sum(on & found[foot]), np.sum(~on & found[foot]), np.sum(on & ~found[foot])]
    scores = {
        k: min(hit / max(1.0, hit + false), hit / max(1.0, hit + missed)) for k, (hit, false, missed) in counts.items()
    }
    cell = min(scores, key=scores.get)
    return float(scores[cell]), cell


def hold_sums(takes, settings: HoldSettings | None) -> dict[tuple, np.ndarray]:
    """(motion type, rate, protocol) -> [summed skate, contact frames, summed squared error, values]
    of the cleanups with feet held by ``settings`` (None: not held)."""
    sums: dict[tuple, np.ndarray] = {}
    for motion, fps, truth, cleaned, shares, cm_per_unit in takes:
        contacts = contact_frames(truth, fps)
        for name, estimate, (share, level) in zip(HOLD_PROTOCOLS, cleaned, shares, strict=True):
            held = hold_feet(estimate, fps, cm_per_unit, weight=min(share, 1.0), settings=settings, jitter_cm=level)
            slides = contact_slides_cm(held, contacts, fps)
            cell = sums.setdefault((motion, fps, name), np.zeros(4))
            cell += [slides.sum(), len(slides), np.sum((held - truth) ** 2), truth.size]
    return sums


def scores(sums: dict[tuple, np.ndarray], pooled: bool) -> dict[tuple, tuple[float, float]]:
    """cell -> (skate cm a frame, RMSE cm); ``pooled``: the motion types together, per (rate, protocol)."""
    cells: dict[tuple, np.ndarray] = {}
    for key, values in sums.items():
        cells.setdefault(key[1:] if pooled else key, np.zeros(4))
        cells[key[1:] if pooled else key] += values
    return {k: (s / max(n, 1.0), float(np.sqrt(sq / size))) for k, (s, n, sq, size) in cells.items()}


def hold_grid():
    for values in itertools.product(*HOLD_GRID.values()):
        v = dict(zip(HOLD_GRID, values, strict=True))
        contacts = planted(v["still_on"], v["still_floor_cm_s"])
        yield HoldSettings(contacts=contacts, blend_s=v["blend_s"], reach_s=v["reach_s"])


def _skate(pooled: dict[tuple, tuple[float, float]]) -> float:
    """The mean skate over the (rate, protocol) cells of PROTOCOL_NAMES."""
    return float(np.mean([s for (_f, p), (s, _r) in pooled.items() if p in PROTOCOL_NAMES]))


def floor_grid(below: float):
    """``--floor``: the band's shipped hold with each FLOOR_PER_JITTER."""
    shipped = dict(HOLDS)[below]
    return (replace(shipped, floor_per_jitter=k) for k in FLOOR_PER_JITTER)


def tune_hold(takes, grid=lambda below: hold_grid()) -> dict[float, HoldSettings | None]:
    """Each band of HOLDS chosen by the rule at the top, on its rates, from ``grid(band)``; prints
    every setting."""
    chosen = {}
    for below, rates in HOLD_RATES.items():
        band = [t for t in takes if t[1] in rates]
        plain_sums = hold_sums(band, None)
        plain, plain_cells = scores(plain_sums, True), scores(plain_sums, False)
        print(f"below {below:g} fps, not held: " + ", ".join(
            f"{f:g} fps {p} skate {s:.4f} RMSE {r:.4f}" for (f, p), (s, r) in plain.items()
        ))  # fmt: skip
        best = (_skate(plain), None)
        for settings in grid(below):
            sums = hold_sums(band, settings)
            skate = _skate(scores(sums, True))
            cells = scores(sums, False)
            worst = max(cells, key=lambda k: cells[k][1] / plain_cells[k][1])
            ratio = cells[worst][1] / plain_cells[worst][1]
            allowed = ratio <= 1.01
            c = settings.contacts
            verdict = "" if allowed else " (not allowed)"
            print(f"  reach {settings.reach_s} s, still {c.still_on:g}/{c.still_off:g} (floor {c.still_floor_cm_s:g} "
                  f"cm/s, {settings.floor_per_jitter:g} per cm of jitter), blend {settings.blend_s:g} s: skate "
                  f"{skate:.4f}, worst RMSE ratio {ratio:.4f} "
                  f"({worst[0]}, {worst[1]:g} fps, {worst[2]}){verdict}", flush=True)  # fmt: skip
            if allowed and skate < best[0]:
                best = (skate, settings)
        print(f"below {below:g} fps: {best[1]} (skate {best[0]:.4f})")
        chosen[below] = best[1]
    print(f"shipped: {HOLDS}")
    return chosen


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--hold", action="store_true", help="choose the hold of Keep Foot Contacts instead")
    mode.add_argument(
        "--floor", action="store_true", help="choose only the shipped holds' floor per cm of jitter (FLOOR_PER_JITTER)"
    )
    args = parser.parse_args(argv)
    if args.hold or args.floor:
        rates = tuple(r for v in HOLD_RATES.values() for r in v)
        takes = cleaned_takes(args.data, motions=None, rates=rates, names=HOLD_PROTOCOLS)
        tune_hold(takes, floor_grid) if args.floor else tune_hold(takes)
        return 0
    takes = cleaned_takes(args.data)
    best = None
    for values in itertools.product(*GRID.values()):
        v = dict(zip(GRID, values, strict=True))
        settings = replace(
            CONTACTS,
            height_on_cm=v["height_on_cm"],
            height_off_cm=v["height_on_cm"] + v["height_gap_cm"],
            still_on=v["still_on"],
            still_off=2.0 * v["still_on"],
            still_floor_cm_s=v["still_floor_cm_s"],
            min_span_s=v["min_span_s"],
        )
        score, cell = worst_score(takes, settings)
        print(f"{v}: worst {score:.3f} ({cell[0]}, {cell[1]:g} fps, {cell[2]}, {cell[3]} foot)", flush=True)
        if best is None or score > best[0]:
            best = (score, settings)
    print(f"best (worst precision or recall {best[0]:.3f}): {best[1]}")
    print(f"shipped: {CONTACTS}; worst {worst_score(takes, CONTACTS)[0]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
