"""Choose the foot-contact limits (eld_blender/core/contacts.py) on the training and validation subjects.

    python -m model_export.tune_contacts [--data ../shared/data/cmu]

Contacts are labelled on each clean take and found on the shipped `eld`'s cleanup of it with 1 cm
jitter and at SNR 20, at 120 and 30 fps. Each setting of the grid is scored by its worst precision or
recall over feet, rates, protocols and the motion types of the target (walking, running/jumping,
everyday); the best wins, ties going to the first in grid order. The test subjects are not read.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from eld_blender.core.cmu import read_index, take_model_positions
from eld_blender.core.contacts import CONTACTS, foot_contacts
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.protocols import (
    PROTOCOLS,
    addon_denoise,
    addon_missing,
    positions_at_rate,
    protocol_corruption,
    take_seed,
)
from eld_blender.inference import load_model

from .data import SPLIT

MOTIONS = ("walking", "running/jumping", "everyday")
RATES = (120.0, 30.0)
PROTOCOL_NAMES = ("jitter1cm", "snr20")
GRID = dict(
    height_on_cm=(8.0, 10.0, 12.0),
    height_gap_cm=(3.0, 5.0),  # height_off_cm = height_on_cm + this
    still_on=(0.1, 0.15, 0.2),  # still_off = 2 x still_on
    still_floor_cm_s=(20.0, 30.0),
    min_span_s=(0.1, 0.15),
)


def cleaned_takes(data_dir: str) -> list[tuple[str, float, np.ndarray, list[np.ndarray]]]:
    """(motion type, rate, clean take, [eld's cleanup of each protocol]) for the training and validation takes."""
    denoiser = load_model("eld")
    protocols = {p.name: p for p in PROTOCOLS}
    out = []
    for entry in read_index(data_dir):
        if entry.subject not in SPLIT["train"] + SPLIT["val"] or entry.motion_type not in MOTIONS:
            continue
        positions, _ = take_model_positions(entry.path)
        name, rest = Path(entry.path).name, bone_lengths(positions[:1])[0]
        for fps in RATES:
            truth = positions_at_rate(positions, fps)
            cleaned = []
            for protocol in (protocols[n] for n in PROTOCOL_NAMES):
                noisy, missing = protocol_corruption(truth, protocol, take_seed(name, protocol))
                given = addon_missing(noisy, missing, denoiser, rest)
                cleaned.append(addon_denoise(denoiser, noisy, given, rest, fps))
            out.append((entry.motion_type, fps, truth, cleaned))
    return out


def worst_score(takes, settings) -> tuple[float, tuple]:
    """(the worst precision or recall, the cell it is in) over motion types, rates, protocols and feet."""
    counts: dict[tuple, np.ndarray] = {}
    for motion, fps, truth, cleaned in takes:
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
    args = parser.parse_args(argv)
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
