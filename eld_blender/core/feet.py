"""Keep Foot Contacts: planted feet held in place after the cleanup (pure numpy).

Each span where a foot point (ankle or toe) is planted, found on the cleaned motion by
:func:`.contacts.point_contacts` with the stricter limits of the take's rate's hold (:data:`HOLDS`),
holds that point over the floor to the local least-squares line through the span's frames (within
``reach_s`` of each), so its slide goes while a planted foot's slower roll stays; its height is
kept. The hold eases in and out over ``blend_s`` either side of the span (smoothstep, the span
end's correction carried on the foot's own motion), so the foot settles and leaves without a pop.
The ankle reaches its place by two-bone IK on hip-knee-ankle, the knee kept on its side (in the
plane of the cleaned knee), thigh and shin keeping their lengths; the toe follows the ankle, then
turns toward its own held place, the foot keeping its length. The hips and the upper body do not
move.

Positions are (frames, 22, 3) model joints, Y up, in any unit (``cm_per_unit`` says which).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from .contacts import CONTACTS, FOOT_POINTS, UP, ContactSettings, frames_in, point_contacts, runs
from .jointset import MODEL_PARENTS
from .rates import UPSAMPLE_BELOW_FPS


@dataclass(frozen=True)
class HoldSettings:
    """What is held and how it blends."""

    contacts: ContactSettings  # the spans held: planted, stricter than the contacts counted (no heel roll)
    blend_s: float  # the hold eases in and out over this either side of a span
    reach_s: float | None  # each frame held to the local line through its span's frames this near (None: all)
    floor_per_jitter: float = 0.0  # the planted speed floor rises this much (cm/s) a cm of jitter above HELD_JITTER_CM


#: The jitter the holds' limits were chosen at (the 1 cm jitter protocol's takes, cm): up to it a
#: take keeps them, above it the planted speed floor rises (HoldSettings.floor_per_jitter) ...
HELD_JITTER_CM = 1.0
#: ... up to this much jitter (cm), the noisiest of the takes the rise was chosen on (SNR 20): a
#: noisier take gets the floor of this one, not one extrapolated past what was measured.
RISE_JITTER_MOST_CM = 3.0


def planted(still_on: float, still_floor_cm_s: float) -> ContactSettings:
    """The contact limits of a hold: planted below ``still_on`` of the swing speed (at least
    ``still_floor_cm_s``), lifted above 1.5 times that; the counted contacts' other limits."""
    return replace(CONTACTS, still_on=still_on, still_off=1.5 * still_on, still_floor_cm_s=still_floor_cm_s)


#: The shipped holds, chosen on the training and validation subjects (``python -m
#: model_export.tune_contacts --hold``, then ``--floor`` for ``floor_per_jitter``): (rates below this,
#: the hold). Takes below UPSAMPLE_BELOW_FPS are cleaned at twice their rate and keep more slide than
#: the capture's.
HOLDS: tuple[tuple[float, HoldSettings | None], ...] = (
    (UPSAMPLE_BELOW_FPS, HoldSettings(planted(0.05, 10.0), blend_s=0.05, reach_s=0.2, floor_per_jitter=30.0)),
    (float("inf"), HoldSettings(planted(0.02, 5.0), blend_s=0.1, reach_s=0.2, floor_per_jitter=20.0)),
)


def hold_settings(fps: float) -> HoldSettings | None:
    """The shipped hold for a take at ``fps`` (None: feet are not held at that rate)."""
    return next(hold for below, hold in HOLDS if fps < below)


_EPS = 1e-9


def _span_fits(track: npt.NDArray, starts, stops, reach: int) -> npt.NDArray[np.float64]:
    """(frames, k) each span frame's local least-squares line through ``track`` (frames, k), over
    the frames within ``reach`` of it inside its span, evaluated at it; other frames as they are.
    Vectorised through running sums of times and values taken from their span's first frame (no
    window crosses a span), so long takes far from the origin lose no precision."""
    n = len(track)
    out = np.array(track, dtype=np.float64)
    inside = np.zeros(n, bool)
    span_start, span_stop = np.zeros(n, np.int64), np.zeros(n, np.int64)
    for a, b in zip(starts, stops, strict=True):  # spans, not frames
        inside[a:b], span_start[a:b], span_stop[a:b] = True, a, b
    f = np.flatnonzero(inside)
    lo, hi = np.maximum(span_start[f], f - reach), np.minimum(span_stop[f], f + reach + 1)  # [lo, hi)
    t = np.where(inside, np.arange(n) - span_start, 0).astype(np.float64)
    x = np.where(inside[:, None], out - out[span_start], 0.0)

    def total(values):  # sums over [lo, hi) of each frame's window
        running = np.concatenate([np.zeros((1, *values.shape[1:])), np.cumsum(values, axis=0)])
        return running[hi] - running[lo]

    count, st, stt = (hi - lo).astype(np.float64), total(t), total(t * t)
    sx, stx = total(x), total(t[:, None] * x)
    mean_t, mean_x = st / count, sx / count[:, None]
    spread = stt - st * mean_t  # >= 1/2 for two frames or more, 0 for one
    slope = np.where(spread[:, None] > 0.25, (stx - st[:, None] * mean_x) / np.maximum(spread, 0.25)[:, None], 0.0)
    out[f] = out[span_start[f]] + mean_x + slope * (t[f] - mean_t)[:, None]
    return out


def _eased(distance: npt.NDArray, blend_frames: int) -> npt.NDArray[np.float64]:
    """1 at distance 0 easing to 0 at ``blend_frames`` + 1 (smoothstep)."""
    x = np.clip(1.0 - distance / (blend_frames + 1.0), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def held_targets(
    track: npt.NDArray, on: npt.NDArray[np.bool_], blend_frames: int, reach_frames: int | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(targets (frames, 3), weights (frames,)) for one foot point's (frames, 3) track: inside each
    span of ``on`` its place over the floor is the local least-squares line through the span's frames
    within ``reach_frames`` (None: the whole span), so its slide goes and a slower drift stays; its
    height is kept. Outside a span the target is the track moved by the span end's correction, so a
    foot leaving keeps its own speed; between two spans closer than twice ``blend_frames`` the two
    ends' corrections are mixed by their weights, so the target has no step. Weighted 1 inside a
    span, easing to 0 over ``blend_frames`` either side; 0 (and the track) far from every span."""
    n = len(track)
    starts, stops = runs(on)
    targets = np.array(track, dtype=np.float64)
    if not len(starts):
        return targets, np.zeros(n)
    frames = np.arange(n)
    before = np.searchsorted(starts, frames, side="right") - 1  # the last span starting at or before a frame
    after = before + 1
    has_before, has_after = before >= 0, after < len(starts)
    before, after = np.maximum(before, 0), np.minimum(after, len(starts) - 1)
    to_before = np.maximum(0, frames - (stops[before] - 1))
    inside = has_before & (to_before == 0)
    w_before = np.where(has_before, _eased(to_before, blend_frames), 0.0)
    w_after = np.where(has_after, _eased(starts[after] - frames, blend_frames), 0.0)
    ground = [a for a in range(3) if a != UP]
    fitted = _span_fits(track[:, ground], starts, stops, n if reach_frames is None else reach_frames)
    correction = fitted - targets[:, ground]  # on span frames; 0 elsewhere
    c_before, c_after = correction[stops[before] - 1], correction[starts[after]]
    mixed = (w_before[:, None] * c_before + w_after[:, None] * c_after) / np.maximum(w_before + w_after, 1e-12)[:, None]
    weights = np.where(inside, 1.0, np.maximum(w_before, w_after))
    targets[:, ground] += np.where(inside[:, None], correction, mixed)  # mixed is 0 far from every span
    return targets, weights


def two_bone_ik(
    hip: npt.NDArray, knee: npt.NDArray, goal: npt.NDArray, thigh: npt.NDArray, shin: npt.NDArray,
    pole_hint: npt.NDArray,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:  # fmt: skip
    """(knee, ankle, solved) per frame, all (frames, 3) but ``solved`` (frames,): the ankle at
    ``goal`` (or as near as the leg reaches), thigh and shin of the given (frames,) lengths, the knee
    in the plane of the hip, the goal and the old ``knee`` (or, for a straight leg, ``pole_hint``'s
    direction: where the toes point). ``solved`` is False where neither gives a side, or the goal
    is at the hip."""
    reach = goal - hip
    distance = np.linalg.norm(reach, axis=-1)
    span = np.clip(distance, np.abs(thigh - shin) + 1e-6, thigh + shin - 1e-6)
    axis = reach / np.maximum(distance, _EPS)[:, None]

    def side(v):
        off = v - np.sum(v * axis, axis=-1, keepdims=True) * axis
        return off, np.linalg.norm(off, axis=-1)

    off, size = side(knee - hip)
    hint, hint_size = side(pole_hint)
    bent = size > 1e-4 * np.maximum(thigh, _EPS)
    hinted = hint_size > 1e-3 * np.linalg.norm(pole_hint, axis=-1)  # a toe along the leg gives no side
    off = np.where(bent[:, None], off, hint)
    size = np.where(bent, size, hint_size)
    solved = (distance > _EPS) & (bent | (hinted & (hint_size > _EPS)))
    pole = off / np.maximum(size, _EPS)[:, None]
    along = (thigh**2 - shin**2 + span**2) / (2.0 * span)
    up = np.sqrt(np.maximum(thigh**2 - along**2, 0.0))
    new_knee = hip + along[:, None] * axis + up[:, None] * pole
    return new_knee, hip + span[:, None] * axis, solved


def planted_limits(settings: HoldSettings, jitter_cm: float = float("nan")) -> ContactSettings:
    """The planted limits of ``settings`` for a take with ``jitter_cm`` of estimated jitter: a noisier
    take's still foot moves faster in the cleanup, so the speed floor rises with the jitter above
    HELD_JITTER_CM (``floor_per_jitter`` cm/s a cm), up to RISE_JITTER_MOST_CM."""
    above = min(float(jitter_cm), RISE_JITTER_MOST_CM) - HELD_JITTER_CM if not np.isnan(jitter_cm) else 0.0
    if settings.floor_per_jitter <= 0.0 or above <= 0.0:
        return settings.contacts
    floor = settings.contacts.still_floor_cm_s + settings.floor_per_jitter * above
    return replace(settings.contacts, still_floor_cm_s=floor)


def hold_feet(
    joint_positions: npt.NDArray,  # (frames, 22, 3) cleaned, finite
    fps: float,
    cm_per_unit: float = 1.0,
    weight: float = 1.0,  # how much of the hold to take (the share of the cleanup the take asked for)
    settings: HoldSettings | None | str = "shipped",  # "shipped": the hold for this rate (HOLDS)
    jitter_cm: float = float("nan"),  # the take's estimated jitter before the cleanup (NaN: not known)
) -> npt.NDArray[np.float64]:
    """The positions with each planted foot point held in place (see the module's text); the other
    joints unchanged. Vectorised over frames; a loop over the two feet and their spans."""
    out = np.array(joint_positions, dtype=np.float64)
    settings = hold_settings(fps) if settings == "shipped" else settings
    if settings is None or weight <= 0.0 or len(out) < 2:
        return out
    contacts = planted_limits(settings, jitter_cm)
    blend_frames = frames_in(settings.blend_s, fps)
    reach = None if settings.reach_s is None else frames_in(settings.reach_s, fps)
    for ankle, toe in FOOT_POINTS.values():
        knee = MODEL_PARENTS[ankle]
        hip = MODEL_PARENTS[knee]
        a, t, k, h = (out[:, j].copy() for j in (ankle, toe, knee, hip))
        if not (np.isfinite(a).all() and np.isfinite(k).all() and np.isfinite(h).all()):
            continue
        goals, weights = {}, {}
        for j, track in ((ankle, a), (toe, t)):
            if not np.isfinite(track).all():
                weights[j] = np.zeros(len(out))
                continue
            on = point_contacts(track * cm_per_unit, fps, contacts)
            goals[j], weights[j] = held_targets(track, on, blend_frames, reach)
            weights[j] = weights[j] * weight
        if not (weights[ankle].any() or weights[toe].any()):
            continue
        thigh, shin = np.linalg.norm(k - h, axis=-1), np.linalg.norm(a - k, axis=-1)
        new_a = a
        if weights[ankle].any():
            goal = a + weights[ankle][:, None] * (goals[ankle] - a)
            hint = (t - a) if np.isfinite(t).all() else np.zeros_like(a)
            new_k, reached, solved = two_bone_ik(h, k, goal, thigh, shin, hint)
            moved = solved & (weights[ankle] > 0)
            new_a = np.where(moved[:, None], reached, a)
            out[:, knee] = np.where(moved[:, None], new_k, k)
            out[:, ankle] = new_a
        if np.isfinite(t).all():
            foot = np.linalg.norm(t - a, axis=-1)
            follow = t + (new_a - a)
            goal = follow + weights[toe][:, None] * (goals[toe] - follow) if toe in goals else follow
            aim = goal - new_a
            size = np.linalg.norm(aim, axis=-1)
            placed = new_a + foot[:, None] * aim / np.maximum(size, _EPS)[:, None]
            changed = ((weights[ankle] > 0) | (weights[toe] > 0)) & (size > _EPS)  # elsewhere the toe is as it was
            out[:, toe] = np.where(changed[:, None], placed, t)
    return out
