"""Faults, what a body cannot do: found on the synthetic fault suite, never on clean motion of any
kind, and repaired by the model on the test subjects' takes (real CMU data)."""

import numpy as np
import pytest

from eld_blender.core.cleanup import detect_faults, fault_counts, fault_runs
from eld_blender.core.cmu import take_model_positions
from eld_blender.core.corruption import FAULT_VISIBLE_CM, add_joint_jumps, add_limb_flips, add_limb_swaps, fault_places
from eld_blender.core.detect import (
    FAULT_KINDS,
    FAULT_SPEED_MPS,
    descendants,
    fault_spans,
    find_faults,
    joint_major,
    twisted_limbs,
)
from eld_blender.core.jointset import MODEL_JOINTS, MODEL_PARENTS
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.protocols import FAULT_PROTOCOLS, positions_at_rate, protocol_faults, take_seed
from eld_blender.core.rotations import lengths

#: the test subjects' takes of each kind of motion: walk, run, boxing, everyday, a dance with no solver spin
TEST_TAKES = ["02_01.bvh", "02_03.bvh", "02_05.bvh.gz", "02_10.bvh.gz", "05_03.bvh"]
#: fast motion from the training subjects (the limits were set above it): martial-arts kicks and strikes
FAST_TAKES = ["135_martial-acrnn04.bvh.gz", "135_martial-acrnn06.bvh.gz", "135_martial-acrnn07.bvh.gz"]


def _flagged(found: dict) -> np.ndarray:
    return np.logical_or.reduce([found[kind] for kind in FAULT_KINDS])


@pytest.fixture(scope="module")
def takes(cmu_dir):
    return {name: take_model_positions(cmu_dir / name)[0] for name in TEST_TAKES + FAST_TAKES}


@pytest.mark.parametrize("fps", [24.0, 30.0, 60.0, 120.0])
def test_clean_motion_of_every_kind_has_no_faults(takes, fps):
    """Fast is not faulty: no frame of a clean walk, run, boxing, everyday, dance or martial-arts take
    is taken for a fault, at any rate."""
    for name, positions in takes.items():
        at_rate = positions_at_rate(positions, fps)
        found = find_faults(at_rate, fps)
        assert not _flagged(found).any(), (name, {k: fault_runs(v.any(axis=1)) for k, v in found.items() if v.any()})


@pytest.mark.parametrize(("fps", "least"), [(120.0, 0.95), (60.0, 0.9)])
def test_the_fault_suite_is_found(takes, fps, least):
    """Flips, swaps and jumps on 0.5 cm of jitter: at 120 fps at least 95% of their faulty
    joint-frames go in as missing (90% at 60 fps), on the test subjects' takes."""
    for protocol in FAULT_PROTOCOLS:
        hit, total = _suite_found(takes, protocol, fps)
        assert total > 50, protocol.name
        assert hit >= least * total, (protocol.name, hit, total)


def _suite_found(takes, protocol, fps: float) -> tuple[int, int]:
    """(found, all) faulty joint-frames of ``protocol``'s faults on the test takes at ``fps``."""
    hit = total = 0
    for name in TEST_TAKES:
        truth = positions_at_rate(takes[name], fps)
        noisy, _, faults = protocol_faults(truth, protocol, take_seed(name, protocol))
        found = detect_faults(noisy, np.zeros(faults.shape, bool), bone_lengths(truth[:1])[0], fps=fps)
        hit += int((_flagged(found) & faults).sum())
        total += int(faults.sum())
    return hit, total


@pytest.mark.parametrize("fps", [24.0, 30.0])
def test_a_jump_that_stretches_its_bones_is_found_at_low_rates(takes, fps):
    """At 24 and 30 fps a step of 10-12 cm is no more than fast motion's (a kick steps a shin 13-17 cm
    a frame), but a joint that jumps off its bones stretches them as no motion does: jumps of 10 and
    12 cm along the bone to the parent, on 0.5 cm of jitter, are found on every take, their frames
    and no others taken for jumps."""
    from eld_blender.core.corruption import add_jitter_cm

    rng = np.random.default_rng(3)
    for name in TEST_TAKES:
        truth = positions_at_rate(takes[name], fps)
        noisy = add_jitter_cm(truth, 0.5, rng)
        jumped = []
        for joint, frame, cm in (("lForeArm", len(truth) // 3, 10.0), ("rFoot", 2 * len(truth) // 3, 12.0)):
            j = MODEL_JOINTS.index(joint)
            along = truth[frame, j] - truth[frame, MODEL_PARENTS[j]]
            noisy[frame : frame + 6, j] += cm * along / np.linalg.norm(along)
            jumped.append((j, frame))
        jumps = find_faults(noisy, fps)["jumps"]
        for j, frame in jumped:
            assert jumps[frame : frame + 6, j].all(), (name, MODEL_JOINTS[j], np.flatnonzero(jumps[:, j]))
        others = jumps.copy()
        for j, frame in jumped:
            others[frame - 1 : frame + 7, j] = False  # the jump and its step margin
        found = {MODEL_JOINTS[j]: fault_runs(others[:, j]) for j in np.flatnonzero(others.any(axis=0))}
        assert not others.any(), (name, found)


@pytest.mark.parametrize("fps", [24.0, 30.0])
def test_a_limb_flipped_longer_than_a_kick_is_found_at_low_rates(takes, fps):
    """At 24 and 30 fps a flip's bone step is no larger than a kick's, and the bone-step finder pairs
    an entry and its exit only within 0.4 s; turned about the thigh or upper arm and back by the same
    angle, a flip is found: the left leg below the knee turned 120 degrees for 15 frames and the right hand -100
    degrees for 12, on 0.5 cm of jitter, are found on every frame of every take, the twist finder
    marking those frames and no others."""
    from eld_blender.core.corruption import add_jitter_cm
    from eld_blender.core.rotations import axis_angle_to_matrix

    rng = np.random.default_rng(3)
    for name in TEST_TAKES:
        truth = positions_at_rate(takes[name], fps)
        noisy = add_jitter_cm(truth, 0.5, rng)
        flips = [(("lThigh", "lShin", "lFoot", "lFoot_end"), len(truth) // 4, 15, 120.0),
                 (("rShldr", "rForeArm", "rHand", "rHand_end"), len(truth) // 2, 12, -100.0)]  # fmt: skip
        made = np.zeros(truth.shape[:2], bool)
        for names, frame, count, degrees in flips:
            top, middle, *below = [MODEL_JOINTS.index(n) for n in names]
            span = slice(frame, frame + count)
            axis = noisy[span, middle] - noisy[span, top]
            turn = axis_angle_to_matrix(axis / lengths(axis)[:, None], np.full(count, np.radians(degrees)))
            pivot = noisy[span, middle][:, None]
            noisy[span, below] = np.einsum("fij,fkj->fki", turn, noisy[span, below] - pivot) + pivot
            made[span, below] = True
        spins = find_faults(noisy, fps)["spins"]
        assert spins[made].all(), (
            name,
            {MODEL_JOINTS[j]: fault_runs(spins[:, j]) for j in np.flatnonzero(made.any(0))},
        )
        twisted = twisted_limbs(joint_major(noisy))
        np.testing.assert_array_equal(twisted, made, err_msg=name)


@pytest.mark.parametrize("fps", [24.0, 30.0])
def test_the_flip_suite_is_found_at_low_rates(takes, fps):
    """The fault suite's flips (90-180 degrees for 5-20 frames, on 0.5 cm of jitter): at 24 and
    30 fps at least 95% of their faulty joint-frames go in as missing, on the test subjects' takes."""
    hit, total = _suite_found(takes, next(p for p in FAULT_PROTOCOLS if p.name == "flips"), fps)
    assert total > 100 and hit >= 0.95 * total, (hit, total)


def test_a_kick_straightening_through_a_frame_is_no_flip(takes):
    """A snap kick at 24 fps straightens the knee through one frame, where the foot has no radius
    about the thigh and its turn reads as anything: with 0.5 cm of jitter and the spikes protocol's
    20 cm spikes, nothing of the martial-arts takes is taken for a twist (the least radius about a
    step, and a lone turn, each keep it out)."""
    from eld_blender.core.detect import FAULT_NOISE_MULTIPLE, local_jitter_cm
    from eld_blender.core.protocols import PROTOCOLS, protocol_corruption

    protocol = next(p for p in PROTOCOLS if p.name == "spikes")
    for name in FAST_TAKES:
        truth = positions_at_rate(takes[name], 24.0)
        noisy, missing = protocol_corruption(truth, protocol, take_seed(name, protocol))
        found = detect_faults(noisy, missing, bone_lengths(truth[:1])[0], fps=None)
        positions = joint_major(np.where((missing | found["spikes"])[..., None], np.nan, noisy))
        floor = FAULT_NOISE_MULTIPLE * local_jitter_cm(positions, 24.0)
        twisted = twisted_limbs(positions, 1.0, floor)
        assert not twisted.any(), (name, fault_runs(twisted.any(axis=1)))


def test_two_solver_spins_a_moment_apart_are_not_one_flip(cmu_dir):
    """05_16's right leg spins twice, 0.4 s apart, each turning for frames on end. Cleaned from the
    1 cm jitter protocol at 24 fps, as the evaluation's second pass has it, its output is taken for a
    twist nowhere outside the capture's glitches (an entry in one spin paired with an exit in the
    other took the real motion between them)."""
    from eld_blender.core.detect import FAULT_NOISE_MULTIPLE, local_jitter_cm
    from eld_blender.core.protocols import PROTOCOLS, addon_denoise, addon_missing, protocol_corruption
    from eld_blender.inference import load_model
    from model_export.evaluate import glitches_at_rate

    model, fps = load_model("eld"), 24.0
    truth_120 = take_model_positions(cmu_dir / "05_16.bvh.gz")[0]
    truth = positions_at_rate(truth_120, fps)
    protocol = next(p for p in PROTOCOLS if p.name == "jitter1cm")
    noisy, missing = protocol_corruption(truth, protocol, take_seed("05_16.bvh.gz", protocol))
    rest = bone_lengths(truth[:1])[0]
    once = addon_denoise(model, noisy, addon_missing(noisy, missing, model, rest, fps), rest, fps)
    cm_per_unit = 1.0 / model.body_scale(rest)
    positions = joint_major(once)
    floor = FAULT_NOISE_MULTIPLE * local_jitter_cm(positions, fps, cm_per_unit)
    twisted = twisted_limbs(positions, cm_per_unit, floor).any(axis=1)
    glitches = glitches_at_rate(truth_120, fps)
    assert glitches[36:46].all() and glitches[62:70].all()  # the two spins
    assert not (twisted & ~glitches).any(), fault_runs(twisted & ~glitches)


def test_faults_are_seeded_apart_and_move_what_they_say(takes):
    """Each corruption is the same for the same seed, its faults do not overlap, flips and swaps keep
    every bone's length, and the faulty entries are exactly those moved FAULT_VISIBLE_CM or more."""
    truth = takes["02_01.bvh"]
    places = fault_places(len(truth), np.random.default_rng(0), 3, 30, 20.0)
    assert len(places) == round(20.0 * len(truth) / 1000) and places[0][0] >= 10 and sum(places[-1]) <= len(truth) - 10
    assert all(a + n + 10 <= b for (a, n), (b, _) in zip(places, places[1:], strict=False))
    for corrupt in (add_limb_flips, add_limb_swaps, add_joint_jumps):
        once, faults = corrupt(truth, np.random.default_rng(4))
        again, _ = corrupt(truth, np.random.default_rng(4))
        np.testing.assert_array_equal(once, again)
        moved = lengths(once - truth)
        np.testing.assert_array_equal(faults, moved >= FAULT_VISIBLE_CM)
        assert faults.any() and (moved[~faults] < FAULT_VISIBLE_CM).all()
        if corrupt is add_limb_flips:
            np.testing.assert_allclose(bone_lengths(once), bone_lengths(truth), atol=1e-9)
        if corrupt is add_joint_jumps:  # one joint at a time, 10-30 cm
            assert (faults.sum(axis=1) <= 1).all() and moved[faults].max() <= 30.0 + 1e-9


def test_a_swap_is_found_on_both_limbs_for_its_frames(takes):
    truth = takes["02_01.bvh"].copy()
    left = [MODEL_JOINTS.index(n) for n in ("lShin", "lFoot", "lFoot_end")]
    right = [MODEL_JOINTS.index(n) for n in ("rShin", "rFoot", "rFoot_end")]
    noisy = truth.copy()
    noisy[300:312, left], noisy[300:312, right] = truth[300:312, right], truth[300:312, left]
    swaps = find_faults(noisy, 120.0)["swaps"]
    assert swaps[300:312][:, left + right].all()
    assert fault_runs(swaps.any(axis=1)) == [(299, 312)]  # the swap, and the sound frame either side
    unmapped = noisy.copy()
    unmapped[:, MODEL_JOINTS.index("lFoot_end")] = np.nan  # a rig without toes: the rest of the legs tell
    assert find_faults(unmapped, 120.0)["swaps"][300:312][:, [left[0], right[0]]].all()


def test_a_joint_next_to_an_unmapped_one_is_still_found_jumping(takes):
    truth = takes["02_01.bvh"].copy()
    foot, toe = MODEL_JOINTS.index("lFoot"), MODEL_JOINTS.index("lFoot_end")
    noisy = truth.copy()
    noisy[200:206, foot] += np.array([0.0, 15.0, 0.0])
    noisy[:, toe] = np.nan
    jumps = find_faults(noisy, 120.0)["jumps"]
    assert jumps[200:206, foot].all() and fault_runs(jumps[:, foot]) == [(199, 206)]


def test_a_joint_too_fast_is_found_from_entry_to_exit():
    """A joint moving faster than the limit for a few frames and back is one fault, every frame
    between its two fast steps missing; one fast step alone marks its own frames."""
    events = np.zeros((99, 2), bool)
    events[[20, 21, 30], 0] = True  # an entry over two steps, an exit
    events[70, 1] = True
    spans = fault_spans(events, margin_frames=1, span_frames=40)
    assert fault_runs(spans[:, 0]) == [(19, 32)] and fault_runs(spans[:, 1]) == [(69, 72)]
    events[0, 0] = True  # a jump from the take's first pose pairs with nothing
    assert fault_runs(fault_spans(events, margin_frames=1, span_frames=40)[:, 0]) == [(19, 32)]


def test_a_spun_bone_takes_what_hangs_from_it():
    below = descendants(MODEL_PARENTS)
    shin = MODEL_JOINTS.index("rShin")
    assert {MODEL_JOINTS[j] for j in np.flatnonzero(below[shin])} == {"rShin", "rFoot", "rFoot_end"}


def test_the_summary_counts_faults_by_kind(takes):
    truth = takes["02_01.bvh"]
    noisy, faults = add_limb_swaps(truth, np.random.default_rng(2))
    found = detect_faults(noisy, np.zeros(faults.shape, bool), bone_lengths(truth[:1])[0], fps=120.0)
    counts = fault_counts(found)
    assert counts["faults_found"]["swaps"] == len(fault_runs(faults.any(axis=1)))
    assert counts["fault_frames_repaired"] >= faults.any(axis=1).sum()
    clean = fault_counts(detect_faults(truth, np.zeros(faults.shape, bool), bone_lengths(truth[:1])[0], fps=120.0))
    assert clean == {"faults_found": dict.fromkeys(FAULT_KINDS, 0), "fault_frames_repaired": 0}


def test_a_reference_pose_before_the_motion_is_no_fault(cmu_dir):
    """A BVH's T-pose frame before the motion (every CMU take has one) jumps to the first pose faster
    than any body: it is the take's first pose, not a fault, and stays as it is."""
    from eld_blender.core.bvh import read_bvh
    from eld_blender.core.jointset import motion_model_positions

    whole = motion_model_positions(read_bvh(cmu_dir / "02_01.bvh"))  # the T-pose frame included
    assert np.linalg.norm(np.diff(whole[:2], axis=0), axis=-1).max() * 1.2 > FAULT_SPEED_MPS
    assert not _flagged(find_faults(whole, 120.0)).any()
    assert not _flagged(find_faults(whole[::-1], 120.0)).any()  # nor after it


def test_fault_words_say_what_was_found_or_that_nothing_was():
    from eld_blender.core.detect import fault_words

    assert fault_words({"faults_found": dict.fromkeys(FAULT_KINDS, 0), "fault_frames_repaired": 0}) == "no faults found"
    found = {"faults_found": {"fast": 0, "spins": 2, "swaps": 1, "jumps": 0}, "fault_frames_repaired": 1}
    assert fault_words(found) == "3 faults repaired on 1 frame: 2 spinning bones, 1 left/right swap"
    assert fault_words(found, "found").startswith("3 faults found")
    assert fault_words({}) == "" and fault_words({"frames": 10}) == ""  # not looked for, or an older summary


def test_a_lost_bone_turns_through_its_gap_keeping_its_length():
    from eld_blender.core.pipeline import turned_between

    angles = np.radians(np.arange(11) * 15.0)  # a 40 cm bone turning 150 degrees over 10 frames
    offsets = 40.0 * np.stack([np.cos(angles), np.sin(angles), np.zeros(11)], axis=-1)
    known = np.zeros(11, bool)
    known[[0, 10]] = True
    filled = turned_between(offsets, known)
    np.testing.assert_allclose(filled, offsets, atol=1e-9)  # the same turn, every frame
    straight = turned_between(np.array([[40.0, 0, 0], [0, 0, 0], [-40.0, 0, 0]]), np.array([True, False, True]))
    np.testing.assert_allclose(straight[1], 0.0, atol=1e-12)  # opposite ways: no turn to choose, a straight line
    small = turned_between(offsets[:3], np.array([True, False, True]))  # 30 degrees: the straight line, as before
    np.testing.assert_allclose(small[1], (offsets[0] + offsets[2]) / 2)
    held = turned_between(offsets, np.r_[False, False, True, np.zeros(8, bool)])
    np.testing.assert_allclose(held, np.broadcast_to(offsets[2], held.shape))  # held beyond the only known frame


def test_a_scaled_takes_rows_are_named_by_their_scene_frames():
    from eld_blender.core.cleanup import scene_frame

    assert scene_frame(1, 1.0, 9) == 10 and scene_frame(1, 0.8, 5) == 5 and scene_frame(1, 0.8, 4) == 4.2


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_no_joint_of_a_cleaned_dance_take_moves_faster_than_a_body(cmu_dir, fps):
    """Every dance take of subject 05 (eight with solver spins up to 107 m/s) cleaned as the
    operator and the batch clean it: no joint faster than 25 m/s, every bone at its rest length."""
    from eld_blender.core.bvh import read_bvh
    from eld_blender.core.cleanup import clean_take
    from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES, read_index
    from eld_blender.core.jointset import CMU_BVH_JOINT_MAP
    from eld_blender.core.protocols import motion_at_rate
    from eld_blender.core.skeleton import local_transforms
    from eld_blender.inference import load_model

    model, spun = load_model("eld"), 0
    dances = [e.path for e in read_index(cmu_dir) if e.subject == "05" and e.motion_type == "dancing"]
    assert len(dances) == 15
    for path in dances:
        motion = motion_at_rate(read_bvh(path).frames(CMU_LEAD_IN_FRAMES), fps)
        translations, rotations = local_transforms(motion)
        resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
        result = clean_take(motion.skeleton, rotations, translations, resolved, model, fps=fps)
        before, after = (_top(p, fps) for p in (result.original_positions, result.cleaned_positions))
        spun += before > FAULT_SPEED_MPS
        assert after < FAULT_SPEED_MPS, (path, before, after, result.summary["faults_found"])
        np.testing.assert_allclose(bone_lengths(result.cleaned_positions), bone_lengths(result.original_positions),
                                   atol=1e-6)  # fmt: skip
    assert spun >= (8 if fps == 120.0 else 7)


def _top(positions: np.ndarray, fps: float) -> float:
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=-1).max() * fps / 100.0)
