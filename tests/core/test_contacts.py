"""Foot contacts found from the motion, on real CMU walking and running takes."""

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.contacts import (
    FOOT_POINTS,
    contact_frames,
    drop_short_spans,
    foot_contacts,
    frames_in,
    hysteresis,
    point_contacts,
    point_speed_cm_s,
)
from eld_blender.core.corruption import add_jitter_cm
from eld_blender.core.metrics import contact_slides_cm, floor_depths_cm
from eld_blender.core.protocols import positions_at_rate


def _spans(on):
    edges = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def test_hysteresis_holds_a_span_from_its_start_to_its_stop():
    start = np.array([0, 1, 0, 0, 0, 0, 1, 0, 0], bool)
    stop = np.array([0, 0, 0, 1, 0, 0, 0, 0, 1], bool)
    assert hysteresis(start, stop).astype(int).tolist() == [0, 1, 1, 0, 0, 0, 1, 1, 0]
    both = np.array([1, 1, 0, 0], bool), np.array([0, 1, 0, 0], bool)  # where both hold: off, and it stays off
    assert hysteresis(*both).astype(int).tolist() == [1, 0, 0, 0]
    on = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1, 0, 1], bool)
    assert drop_short_spans(on, 2).astype(int).tolist() == [1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0]


def test_a_walk_plants_each_foot_in_turn_and_the_planted_foot_is_still(cmu_dir):
    """02_01 (a walk, test subject): each foot is planted 40-70% of the take (it starts and ends
    mid-stride), in steps of 0.5 s or more, one foot always down, and a planted point slides under
    0.25 cm a frame."""
    positions, fps = take_model_positions(cmu_dir / "02_01.bvh")
    feet = foot_contacts(positions, fps)
    for foot, on in feet.items():
        spans = _spans(on)
        assert 0.4 < on.mean() < 0.7 and len(spans) >= 2 and min(b - a for a, b in spans) >= 0.5 * fps, foot
    assert (feet["left"] | feet["right"]).all()  # walking: one foot is always down
    points = contact_frames(positions, fps)
    slides = contact_slides_cm(positions, points, fps)
    assert np.median(slides) < 0.25
    ankle = FOOT_POINTS["left"][0]
    speed = point_speed_cm_s(positions[:, ankle], fps, 0.05)
    assert np.median(speed[points[ankle]]) < 0.2 * np.median(speed[~points[ankle]])


def test_a_running_stance_is_found_though_it_moves_as_fast_as_a_walking_swing(cmu_dir):
    """02_03 (a run): short stances, a third of the time or less per foot, each found; the limit is
    the point's own swing speed, not one speed for every motion."""
    positions, fps = take_model_positions(cmu_dir / "02_03.bvh")
    feet = foot_contacts(positions, fps)
    for foot, on in feet.items():
        spans = _spans(on)
        assert 0.15 < on.mean() < 0.45 and len(spans) >= 2, foot
        assert max(b - a for a, b in spans) < 0.5 * fps, foot  # a running stance is brief
    ankle = FOOT_POINTS["right"][0]
    stance = point_speed_cm_s(positions[:, ankle], fps, 0.05)[contact_frames(positions, fps)[ankle]]
    assert np.median(stance) > 30.0  # faster than a walking stance: a fixed 30 cm/s limit would miss it


@pytest.mark.parametrize("fps", [120.0, 30.0])
def test_contacts_survive_the_jitter_left_after_cleaning_and_agree_across_rates(cmu_dir, fps):
    """0.3 cm of jitter (about what the cleanup leaves) changes the contacts of a walk by under 10%
    of its contact frames, and the walk at 30 fps has the contacts of every fourth 120 fps frame."""
    positions, _ = take_model_positions(cmu_dir / "02_01.bvh")
    reference = foot_contacts(positions, 120.0)
    take = positions_at_rate(positions, fps)
    labels = foot_contacts(take, fps)
    noisy = foot_contacts(add_jitter_cm(take, 0.3, np.random.default_rng(0)), fps)
    step = int(120 / fps)
    for foot in labels:
        assert np.mean(labels[foot] == reference[foot][::step][: len(take)]) > 0.9, foot
        hits = np.sum(labels[foot] & noisy[foot])
        assert hits / noisy[foot].sum() > 0.9 and hits / labels[foot].sum() > 0.9, foot


def test_feet_that_never_rest_have_no_contacts_and_a_mostly_missing_track_none_either():
    """Feet sliding on the floor at 1 m/s never rest (their swing speed is their speed, and never
    below 20 cm/s); a track seen on two frames apart has no speed to measure."""
    positions = np.zeros((240, 22, 3))
    positions[..., 0] = 100.0 * np.arange(240)[:, None] / 120.0
    assert not any(on.any() for on in foot_contacts(positions, 120.0).values())
    sparse = np.full((100, 3), np.nan)
    sparse[[10, 60]] = 0.0
    assert not point_contacts(sparse, 120.0).any()


def test_skate_and_floor_penetration_measure_slide_and_depth_on_contact_frames(cmu_dir):
    """A planted point held still slides 0; one sliding 0.5 cm a frame slides 0.5 (away from its
    span's ends, where the measuring span reaches past the contact); 2 cm into the floor is 2 deep."""
    positions, fps = take_model_positions(cmu_dir / "02_01.bvh")
    points = contact_frames(positions, fps)
    still, sliding = positions.copy(), positions.copy()
    for j, on in points.items():
        for a, b in _spans(on):  # loops over spans
            still[a:b, j] = positions[a, j]
            sliding[a:b, j] = positions[a, j] + np.array([0.5, 0.0, 0.0]) * np.arange(b - a)[:, None]
    np.testing.assert_allclose(np.median(contact_slides_cm(still, points, fps)), 0.0, atol=1e-12)
    assert np.median(contact_slides_cm(sliding, points, fps)) == pytest.approx(0.5)
    floors = {j: float(np.percentile(positions[:, j, 1], 5)) for j in points}
    sunk = still.copy()
    for j in points:
        sunk[:, j, 1] = floors[j] - 2.0
    depths = floor_depths_cm(sunk, points, floors)
    assert len(depths) == sum(on.sum() for on in points.values())
    np.testing.assert_allclose(depths, 2.0)


def test_spans_in_frames_agree_for_a_rate_a_little_under_its_nominal_value(cmu_dir):
    """The speed span (50 ms) is 2 frames at 30 fps, and at 29.97 fps or a 30 fps take read from
    keys 0.8 frames apart (29.99996) too: the contacts, the hold and the skate do not jump there."""
    assert [frames_in(0.05, f) for f in (29.97, 29.99996, 30.0)] == [2, 2, 2]
    assert [frames_in(0.05, f) for f in (24.0, 60.0, 120.0)] == [1, 3, 6]
    assert frames_in(0.001, 24.0) == 1
    positions, _ = take_model_positions(cmu_dir / "02_01.bvh")
    take = positions_at_rate(positions, 30.0)
    at_30, near_30 = foot_contacts(take, 30.0), foot_contacts(take, 29.99996)
    assert all(np.array_equal(at_30[f], near_30[f]) for f in at_30)
