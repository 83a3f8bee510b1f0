"""Keep Foot Contacts (core/feet.py): planted feet held, the legs solved to them, on real takes."""

from dataclasses import replace

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.contacts import FOOT_POINTS, UP, contact_frames
from eld_blender.core.feet import (
    HELD_JITTER_CM,
    HOLDS,
    RISE_JITTER_MOST_CM,
    held_targets,
    hold_feet,
    hold_settings,
    planted_limits,
    two_bone_ik,
)
from eld_blender.core.jointset import MODEL_PARENTS
from eld_blender.core.metrics import contact_slides_cm, floor_depths_cm, rmse_cm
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

LEGS = [j for ankle, toe in FOOT_POINTS.values() for j in (MODEL_PARENTS[MODEL_PARENTS[ankle]], MODEL_PARENTS[ankle],
                                                           ankle, toe)]  # fmt: skip


def test_two_bone_ik_reaches_the_goal_with_the_lengths_and_the_knee_on_its_side():
    """Random bent legs and goals within reach: the ankle lands on the goal, thigh and shin keep
    their lengths, and the knee stays on the side it bent to; a goal out of reach gets a straight
    leg pointing at it; a straight leg bends toward the hint (where the toes point)."""
    rng = np.random.default_rng(0)
    n = 500
    hip = rng.normal(size=(n, 3)) * 10
    thigh, shin = rng.uniform(35, 45, n), rng.uniform(35, 45, n)
    knee = hip + thigh[:, None] * _unit(rng.normal(size=(n, 3)))
    ankle = knee + shin[:, None] * _unit(rng.normal(size=(n, 3)))
    goal = ankle + rng.normal(size=(n, 3)) * 2.0
    reach = np.linalg.norm(goal - hip, axis=-1)
    ok = (reach < thigh + shin - 0.1) & (reach > np.abs(thigh - shin) + 0.1)
    new_knee, new_ankle, solved = two_bone_ik(hip, knee, goal, thigh, shin, np.zeros((n, 3)))
    assert solved[ok].all() and ok.sum() > 400
    assert np.abs(new_ankle - goal)[ok].max() < 1e-9
    assert np.abs(np.linalg.norm(new_knee - hip, axis=-1) - thigh).max() < 1e-9
    assert np.abs(np.linalg.norm(new_ankle - new_knee, axis=-1) - shin).max() < 1e-9
    axis = _unit(goal - hip)
    side = lambda k: k - hip - np.sum((k - hip) * axis, axis=-1, keepdims=True) * axis  # noqa: E731
    assert (np.sum(side(new_knee) * side(knee), axis=-1)[ok] > 0).all()

    far = hip + (thigh + shin + 5.0)[:, None] * axis
    _, at, _ = two_bone_ik(hip, knee, far, thigh, shin, np.zeros((n, 3)))
    assert np.abs(np.linalg.norm(at - hip, axis=-1) - (thigh + shin)).max() < 1e-5
    assert np.abs(_unit(at - hip) - axis).max() < 1e-9  # straight, pointing at the goal
    straight_hip, straight_knee = np.zeros((1, 3)), np.array([[0.0, -40.0, 0.0]])
    bent_knee, _, solved = two_bone_ik(
        straight_hip, straight_knee, np.array([[0.0, -70.0, 0.0]]), np.array([40.0]), np.array([40.0]),
        np.array([[0.0, 0.0, 10.0]]),
    )  # fmt: skip
    assert solved[0] and bent_knee[0, 2] > 15.0  # forward, toward the toes
    _, _, solved = two_bone_ik(
        straight_hip, straight_knee, np.array([[0.0, -70.0, 0.0]]), np.array([40.0]), np.array([40.0]),
        np.array([[0.0, -10.0, 0.001]]),
    )  # fmt: skip
    assert not solved[0]  # toes along the leg: no side to bend to, left as it was


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_a_span_is_held_to_its_line_and_eased_in_and_out_on_the_foot_s_own_motion():
    """A point that drifts and jitters through a planted span: inside it the target is the span's
    least-squares line (the jitter gone, the drift kept), or with a reach the local line through
    the frames that near; the height is kept; the weight is 1 inside, eases to 0 over the blend
    frames either side (smoothly), and outside the span the target moves with the point."""
    n = 100
    t = np.arange(n, dtype=float)
    jitter = 0.5 * (-1.0) ** t
    track = np.stack([0.1 * t + jitter, 5.0 + np.sin(t), 3.0 + jitter], axis=1)
    on = (t >= 30) & (t < 60)
    targets, weights = held_targets(track, on, blend_frames=5)
    assert (weights[on] == 1.0).all() and (weights[:24] == 0).all() and (weights[66:] == 0).all()
    assert 0 < weights[27] < weights[28] < weights[29] < 1 and np.all(np.diff(weights[60:66]) < 0)
    for axis in (0, 2):
        line = np.polyval(np.polyfit(t[on], track[on, axis], 1), t[on])
        np.testing.assert_allclose(targets[on, axis], line, atol=1e-9)
    assert np.abs(np.diff(targets[on, 0]) - 0.1).max() < 0.01 and np.ptp(targets[on, 2]) < 0.2  # of 1 cm
    np.testing.assert_allclose(targets[:, UP], track[:, UP])
    after = np.arange(60, 65)  # carried on the point's own motion: the span end's correction, constant
    np.testing.assert_allclose(targets[after] - track[after], np.broadcast_to(targets[59] - track[59], (5, 3)))
    local, _ = held_targets(track, on, blend_frames=5, reach_frames=3)
    for f in (30, 31, 45, 59):  # each frame's line through the span frames within 3 of it
        window = np.arange(max(30, f - 3), min(60, f + 4))
        np.testing.assert_allclose(local[f, 0], np.polyval(np.polyfit(window, track[window, 0], 1), f), atol=1e-9)
    none, zero = held_targets(track, np.zeros(n, bool), blend_frames=5)
    assert (zero == 0).all() and np.array_equal(none, track)


@pytest.fixture(scope="module")
def cleanups(cmu_dir):
    """(take, rate, protocol) -> (clean take, cleaned with the hold, cleaned without), cleaned as the
    add-on cleans: 02_10 (everyday, mostly standing), 02_01 (a walk) and 02_03 (a run), test subject
    02, at 30 and 120 fps, with 1 cm jitter and at SNR 20."""
    model, protocols = load_model("eld"), {p.name: p for p in PROTOCOLS}
    out = {}
    for take in ("02_10.bvh.gz", "02_01.bvh", "02_03.bvh"):
        positions, _ = take_model_positions(cmu_dir / take)
        for fps in (30.0, 120.0):
            truth = positions_at_rate(positions, fps)
            rest = bone_lengths(truth[:1])[0]
            for name in ("jitter1cm", "snr20"):
                noisy, missing = protocol_corruption(truth, protocols[name], take_seed(take, protocols[name]))
                given = addon_missing(noisy, missing, model, rest, fps)
                held, plain = (addon_denoise(model, noisy, given, rest, fps, feet=feet) for feet in (True, False))
                out[take, fps, name] = truth, held, plain
    return out


def _skates(truth, fps, *takes):
    contacts = contact_frames(truth, fps)
    return [contact_slides_cm(p, contacts, fps).mean() for p in takes]


@pytest.mark.parametrize("fps", [30.0, 120.0])
@pytest.mark.parametrize("protocol", ["jitter1cm", "snr20"])
def test_a_standing_take_s_feet_slide_less_and_keep_the_legs_the_floor_and_the_accuracy(cleanups, fps, protocol):
    """02_10 (everyday: standing, turning, stepping): with the hold, less skate on the clean take's
    contacts (with 1 cm jitter under 0.6x: the slide the cleanup left goes); the RMSE at most 1%
    above; every bone of both legs at its length; no deeper in the floor; nothing but the legs
    below the hips moves; and no pop (the feet's largest acceleration at most 5% above)."""
    truth, held, plain = cleanups["02_10.bvh.gz", fps, protocol]
    skate = _skates(truth, fps, plain, held)
    assert skate[1] < (0.6 if protocol == "jitter1cm" else 1.0) * skate[0], skate
    assert rmse_cm(held, truth) <= 1.01 * rmse_cm(plain, truth)
    np.testing.assert_allclose(bone_lengths(held), bone_lengths(plain), atol=1e-9)
    contacts = contact_frames(truth, fps)
    floors = {j: np.percentile(truth[:, j, UP], 5) for j in contacts}
    depths = [floor_depths_cm(p, contacts, floors).mean() for p in (plain, held)]
    assert depths[1] <= depths[0] + 0.01, depths
    others = [j for j in range(22) if j not in LEGS or MODEL_PARENTS[j] == 0]
    assert np.array_equal(held[:, others], plain[:, others])
    feet = [j for pair in FOOT_POINTS.values() for j in pair]
    accel = [np.linalg.norm(np.diff(p[:, feet], 2, axis=0), axis=-1).max() for p in (plain, held)]
    assert accel[1] <= 1.05 * accel[0], accel


@pytest.mark.parametrize("take", ["02_01.bvh", "02_03.bvh"])
@pytest.mark.parametrize("fps", [30.0, 120.0])
@pytest.mark.parametrize("protocol", ["jitter1cm", "snr20"])
def test_a_walk_and_a_run_keep_their_steps(cleanups, take, fps, protocol):
    """02_01 (a walk) and 02_03 (a run), whose cleanups already slide about as much as the capture:
    the hold changes their skate by at most 2% and their RMSE by at most 1%, the feet's roll kept,
    and every leg bone keeps its length."""
    truth, held, plain = cleanups[take, fps, protocol]
    skate = _skates(truth, fps, plain, held)
    assert skate[1] <= 1.02 * skate[0], skate
    assert rmse_cm(held, truth) <= 1.01 * rmse_cm(plain, truth)
    np.testing.assert_allclose(bone_lengths(held), bone_lengths(plain), atol=1e-9)


def test_no_hold_where_the_gate_takes_nothing_and_each_rate_band_has_its_hold(cleanups):
    """Weight 0 (a take the jitter gate leaves alone) or no hold: nothing moves; the rate bands are
    the cleanup's (takes below 50 fps are cleaned at twice their rate)."""
    _truth, _held, plain = cleanups["02_10.bvh.gz", 30.0, "jitter1cm"]
    assert np.array_equal(hold_feet(plain, 30.0, weight=0.0), plain)
    assert np.array_equal(hold_feet(plain, 30.0, settings=None), plain)
    half = hold_feet(plain, 30.0, weight=0.5)
    full = hold_feet(plain, 30.0)
    assert 0 < np.abs(half - plain).max() < np.abs(full - plain).max()
    assert hold_settings(24.0) is hold_settings(49.9) is HOLDS[0][1]
    assert hold_settings(50.0) is hold_settings(240.0) is HOLDS[1][1]


def test_two_close_spans_mix_their_corrections_without_a_step():
    """Spans 3 frames apart with a 3-frame blend: the gap's weight stays up and its correction is
    a mix of the two span ends' (between them, the nearer one weighing more), so the target has no
    step where the nearer span changes."""
    t = np.arange(60.0)
    track = np.stack([2.0 * np.sin(t / 3), np.zeros(60), np.cos(t / 4)], axis=1)
    on = np.zeros(60, bool)
    on[10:20] = on[23:35] = True
    targets, weights = held_targets(track, on, blend_frames=3)
    assert (weights[20:23] > 0.4).all() and weights[21] < weights[20]
    end, start = targets[19] - track[19], targets[23] - track[23]
    for g in (20, 21, 22):
        c = targets[g] - track[g]
        assert np.all((c >= np.minimum(end, start) - 1e-12) & (c <= np.maximum(end, start) + 1e-12)), g
    assert np.abs((targets[20] - track[20]) - end).max() < np.abs((targets[20] - track[20]) - start).max()


def test_the_hold_is_the_same_in_any_unit_and_a_missing_toe_leaves_the_ankle_held(cleanups):
    """The same take in metres (100 cm a unit) is held as in cm; a toe with no finite track is
    left as it is while the ankle is still held."""
    _truth, _held, plain = cleanups["02_10.bvh.gz", 30.0, "jitter1cm"]
    np.testing.assert_allclose(hold_feet(plain / 100.0, 30.0, cm_per_unit=100.0) * 100.0, hold_feet(plain, 30.0),
                               atol=1e-7)  # fmt: skip
    no_toe = plain.copy()
    ankle, toe = FOOT_POINTS["left"]
    no_toe[:, toe] = np.nan
    held = hold_feet(no_toe, 30.0)
    assert np.isnan(held[:, toe]).all() and np.abs(held[:, ankle] - plain[:, ankle]).max() > 0.1


def test_a_take_the_gate_leaves_alone_keeps_its_feet_though_a_gap_is_filled(cmu_dir):
    """A clean walk with a lost knee (a gap the model fills): the jitter gate takes none of the
    correction, so Keep Foot Contacts changes nothing."""
    model = load_model("eld")
    truth, _ = take_model_positions(cmu_dir / "02_01.bvh")
    rest = bone_lengths(truth[:1])[0]
    missing = np.zeros(truth.shape[:2], bool)
    missing[100:130, MODEL_PARENTS[FOOT_POINTS["left"][0]]] = True
    plain, share, _ = model.gated_denoise(truth, missing, rest, fps=120.0)
    held, _, _ = model.gated_denoise(truth, missing, rest, fps=120.0, keep_foot_contacts=True)
    assert share == 0.0 and np.array_equal(held, plain)


def test_the_planted_floor_rises_with_the_take_s_jitter_above_what_the_holds_were_chosen_at():
    """Each band's planted speed floor rises by floor_per_jitter cm/s for each cm of the take's
    estimated jitter above HELD_JITTER_CM; a take with less (spikes, occlusions: about 0.5 cm; 1 cm
    jitter), unknown jitter, or none asked for, keeps the limits the holds were chosen with; one
    noisier than RISE_JITTER_MOST_CM gets that one's floor."""
    for _below, hold in HOLDS:
        base = hold.contacts.still_floor_cm_s
        assert hold.floor_per_jitter > 0
        for calm in (0.5, HELD_JITTER_CM, float("nan")):
            assert planted_limits(hold, calm) is hold.contacts
        assert planted_limits(hold, 2.5).still_floor_cm_s == pytest.approx(
            base + (2.5 - HELD_JITTER_CM) * hold.floor_per_jitter
        )
        most = base + (RISE_JITTER_MOST_CM - HELD_JITTER_CM) * hold.floor_per_jitter
        for noisier in (
            RISE_JITTER_MOST_CM,
            8.0,
            float("inf"),
        ):  # no higher than for the noisiest take it was chosen on
            assert planted_limits(hold, noisier).still_floor_cm_s == pytest.approx(most)
        assert planted_limits(replace(hold, floor_per_jitter=0.0), 2.5) is hold.contacts
        assert replace(planted_limits(hold, 2.5), still_floor_cm_s=base) == hold.contacts  # only the floor moves


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_a_noisy_take_s_planted_feet_are_found_through_its_left_over_noise(cmu_dir, cleanups, fps):
    """02_10 at SNR 20 (its estimated jitter about 2 cm): the floor raised by that jitter holds the
    feet that its cleanup's left-over noise keeps above the fixed floor, so they slide less than with
    the fixed floor, and the RMSE stays within 1% of the cleanup's without a hold."""
    model, protocol = load_model("eld"), next(p for p in PROTOCOLS if p.name == "snr20")
    positions, _ = take_model_positions(cmu_dir / "02_10.bvh.gz")
    truth = positions_at_rate(positions, fps)
    rest = bone_lengths(truth[:1])[0]
    noisy, missing = protocol_corruption(truth, protocol, take_seed("02_10.bvh.gz", protocol))
    given = addon_missing(noisy, missing, model, rest, fps)
    plain, share, level = model.gated_denoise(noisy, given, rest, enforce_bone_lengths=True, fps=fps)
    assert 1.5 < level < 3.0 and share == 1.0
    hold, cm = hold_settings(fps), 1.0 / model.body_scale(rest)
    raised = hold_feet(plain, fps, cm, settings=hold, jitter_cm=level)
    fixed = hold_feet(plain, fps, cm, settings=replace(hold, floor_per_jitter=0.0), jitter_cm=level)
    assert np.array_equal(raised, model.hold_feet(plain, share, rest, fps, level))
    assert np.array_equal(raised, cleanups["02_10.bvh.gz", fps, "snr20"][1])  # as the add-on's cleanup holds them
    skate = _skates(truth, fps, plain, fixed, raised)
    assert skate[2] < 0.95 * skate[1] and skate[1] <= skate[0], skate
    assert rmse_cm(raised, truth) <= 1.01 * rmse_cm(plain, truth)
