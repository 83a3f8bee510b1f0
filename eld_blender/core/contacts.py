"""Foot contacts found from the motion (pure numpy): where a foot point rests on the take's floor.

Per foot, its ankle and its toe: a frame is a contact where the point is near its own floor height
and nearly still, with hysteresis (a span starts below the ``on`` limits and lasts until a point
passes the ``off`` ones) and a shortest span. "Still" is relative to the point's own swing speed in
the take: a running foot's stance moves about as fast as a walking foot's swing (docs/RESULTS.md,
"Foot contacts"), so no one speed in cm/s tells stance from swing in every motion.

Positions are (frames, 22, 3) model joints in cm, Y up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .jointset import MODEL_JOINTS
from .rotations import finite_points

#: foot -> (ankle, toe) model joints
FOOT_POINTS: dict[str, tuple[int, int]] = {
    "left": (MODEL_JOINTS.index("lFoot"), MODEL_JOINTS.index("lFoot_end")),
    "right": (MODEL_JOINTS.index("rFoot"), MODEL_JOINTS.index("rFoot_end")),
}
UP = 1  # Y


@dataclass(frozen=True)
class ContactSettings:
    """Limits of :func:`foot_contacts`, chosen on the training and validation subjects."""

    height_on_cm: float = 8.0  # a span starts within this of the point's own floor height ...
    height_off_cm: float = 13.0  # ... and ends above this
    still_on: float = 0.15  # ... and starts below this share of the point's swing speed ...
    still_off: float = 0.3  # ... and ends above this share
    still_floor_cm_s: float = 20.0  # the start limit never below this, the end one never below twice it
    swing_percentile: float = 95.0  # the point's swing speed: this percentile of its speed in the take
    floor_percentile: float = 5.0  # the point's floor height: this percentile of its height
    speed_span_s: float = 0.05  # speed from the displacement over this either side of a frame
    min_span_s: float = 0.1  # shorter spans are dropped


#: the shipped limits
CONTACTS = ContactSettings()


def frames_in(seconds: float, fps: float) -> int:
    """Whole frames nearest ``seconds`` at ``fps`` (at least 1), a half to even as Python rounds,
    after snapping to a hundredth of a frame: a rate a little under its nominal value (29.97 for
    30, or a rate read from keys 0.8 frames apart) gets the nominal rate's frames."""
    return max(1, round(round(seconds * fps, 2)))


def point_speed_cm_s(
    track: npt.NDArray, fps: float, span_s: float, horizontal: bool = False
) -> npt.NDArray[np.float64]:
    """(frames,) speed of a (frames, 3) track, from its displacement over ``span_s`` either side
    (held at the ends); ``horizontal``: its speed over the floor alone."""
    k = frames_in(span_s, fps)
    padded = np.concatenate([np.repeat(track[:1], k, axis=0), track, np.repeat(track[-1:], k, axis=0)])
    moved = padded[2 * k :] - padded[: -2 * k]
    if horizontal:
        moved = np.delete(moved, UP, axis=-1)
    return np.linalg.norm(moved, axis=-1) * fps / (2 * k)


def floor_slide_cm(track: npt.NDArray, fps: float, settings: ContactSettings = CONTACTS) -> npt.NDArray[np.float64]:
    """(frames,) how far a (frames, 3) track moves over the floor per frame, measured across the
    contacts' speed span either side (foot skate where it is planted)."""
    return point_speed_cm_s(track, fps, settings.speed_span_s, horizontal=True) / fps


def hysteresis(start: npt.NDArray[np.bool_], stop: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """(frames,) on from a frame where ``start`` holds until the next frame where ``stop`` does (a
    frame where both hold is off). Vectorised: each frame takes the state of the last decisive frame."""
    decisive = start | stop
    index = np.where(decisive, np.arange(len(start)), -1)
    last = np.maximum.accumulate(index)
    return np.where(last >= 0, start[np.maximum(last, 0)] & ~stop[np.maximum(last, 0)], False)


def runs(on: npt.NDArray[np.bool_]) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """(starts, stops) of the runs of True in ``on``, each run [start, stop)."""
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def drop_short_spans(on: npt.NDArray[np.bool_], min_frames: int) -> npt.NDArray[np.bool_]:
    """``on`` without its runs shorter than ``min_frames``."""
    starts, stops = runs(on)
    keep = np.zeros(len(on) + 1, dtype=np.int64)
    long = stops - starts >= min_frames
    np.add.at(keep, starts[long], 1)
    np.add.at(keep, stops[long], -1)
    return np.cumsum(keep)[:-1] > 0


def point_floor_cm(track: npt.NDArray, settings: ContactSettings = CONTACTS) -> float:
    """The height a foot point rests at in a (frames, 3) track: a low percentile of its height."""
    seen = track[finite_points(track), UP]
    return float(np.percentile(seen, settings.floor_percentile)) if len(seen) else float("nan")


def point_contacts(track: npt.NDArray, fps: float, settings: ContactSettings = CONTACTS) -> npt.NDArray[np.bool_]:
    """(frames,) contact frames of one foot point's (frames, 3) track in cm, Y up."""
    finite = finite_points(track)
    if finite.sum() < 2:
        return np.zeros(len(track), dtype=bool)
    height = track[:, UP] - point_floor_cm(track, settings)
    speed = point_speed_cm_s(track, fps, settings.speed_span_s)
    measured = np.isfinite(speed)  # a speed needs the frames either side
    if measured.sum() < 2:
        return np.zeros(len(track), dtype=bool)
    swing = np.percentile(speed[measured], settings.swing_percentile)
    still_on = max(settings.still_floor_cm_s, settings.still_on * swing)
    still_off = max(2.0 * settings.still_floor_cm_s, settings.still_off * swing)
    with np.errstate(invalid="ignore"):  # NaN (a missing frame, or one beside it) is neither near nor still
        start = (height < settings.height_on_cm) & (speed < still_on)
        stop = ~finite | ~measured | (height > settings.height_off_cm) | (speed > still_off)
    on = hysteresis(start & ~stop, stop)
    return drop_short_spans(on, frames_in(settings.min_span_s, fps))


def contact_frames(
    joint_positions: npt.NDArray, fps: float, settings: ContactSettings = CONTACTS
) -> dict[int, npt.NDArray[np.bool_]]:
    """model joint -> (frames,) its contact frames, for each foot's ankle and toe."""
    return {j: point_contacts(joint_positions[:, j], fps, settings) for pair in FOOT_POINTS.values() for j in pair}


def foot_contacts(
    joint_positions: npt.NDArray, fps: float, settings: ContactSettings = CONTACTS
) -> dict[str, npt.NDArray[np.bool_]]:
    """foot -> (frames,) True where its ankle or its toe is in contact."""
    points = contact_frames(joint_positions, fps, settings)
    return {foot: points[ankle] | points[toe] for foot, (ankle, toe) in FOOT_POINTS.items()}
