"""Bone-length projection and positions -> rotations, on real takes."""

import numpy as np
import pytest

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES, take_model_positions
from eld_blender.core.corruption import add_jitter_cm
from eld_blender.core.geometry import (
    KNEE_TURN_HELD_S,
    WELL_POSED,
    least_squares_rotation,
    mode_to_rotations,
    place_lost_knees,
    place_unseen_knees,
    project_bone_lengths,
    rotations_to_mode,
    solve_pose,
)
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP, MODEL_JOINTS, skeleton_model_positions
from eld_blender.core.metrics import rmse_cm
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.rotations import euler_to_matrix, matrix_to_euler
from eld_blender.core.skeleton import local_transforms


def _take(cmu_dir, name):
    motion = read_bvh(cmu_dir / name).frames(CMU_LEAD_IN_FRAMES)
    translations, rotations = local_transforms(motion)
    return motion, translations, rotations


def _angle_between(a, b):
    cos = np.clip((np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(cos))


def test_projection_restores_rest_lengths_and_reduces_jitter(cmu_dir):
    motion, t, r = _take(cmu_dir, "02_05.bvh.gz")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    rest = bone_lengths(truth[:1])[0]
    noisy = add_jitter_cm(truth, 1.0, np.random.default_rng(0))
    noisy[:, 0] = truth[:, 0]  # keep the root, so the chain is anchored
    projected = project_bone_lengths(noisy, rest)
    np.testing.assert_allclose(bone_lengths(projected), np.broadcast_to(rest, (len(truth), 22)), atol=1e-9)
    assert np.abs(bone_lengths(noisy) - rest).max() > 1.0
    # Projecting removes the error along each bone; errors still add up down the chains, but the
    # joints next to the root improve
    near_root = [MODEL_JOINTS.index(n) for n in ("abdomen", "rThigh", "lThigh")]
    assert rmse_cm(projected[:, near_root], truth[:, near_root]) < 0.9 * rmse_cm(
        noisy[:, near_root], truth[:, near_root]
    )


def test_projection_keeps_missing_joints_missing():
    positions = np.random.default_rng(1).normal(size=(10, 22, 3)) * 20
    positions[3, 5] = np.nan
    out = project_bone_lengths(positions, np.full(22, 10.0))
    assert np.isnan(out[3, 5]).all() and np.isfinite(np.delete(out[3], 5, axis=0)).all()


@pytest.mark.parametrize("take", ["05_06.bvh.gz", "135_martial-acrnn04.bvh.gz", "14_07.bvh.gz"])
def test_round_trip_rotations_positions_rotations(cmu_dir, take):
    """rotations -> FK -> positions -> solve (from a different pose) -> FK gives the positions back."""
    motion, t, r = _take(cmu_dir, take)
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    start_r, start_t = np.roll(r, 60, axis=0), np.roll(t, 60, axis=0)  # half a second away: far from the truth
    assert np.abs(skeleton_model_positions(motion.skeleton, start_r, start_t, CMU_BVH_JOINT_MAP) - truth).max() > 10
    new_r, new_t = solve_pose(motion.skeleton, start_r, start_t, truth, resolved)
    again = skeleton_model_positions(motion.skeleton, new_r, new_t, CMU_BVH_JOINT_MAP)
    assert np.abs(again - truth).max() < 1e-3
    # bones that positions pin down completely get their rotations back too (hip: 3 targets)
    hip = motion.skeleton.index("hip")
    assert _angle_between(new_r[:, hip], r[:, hip]).max() < 1e-4


def test_round_trip_under_a_scaled_rotated_object(cmu_dir):
    motion, t, r = _take(cmu_dir, "09_06.bvh.gz")
    world = np.eye(4)
    world[:3, :3] = 0.01 * euler_to_matrix(np.array([np.pi / 2, 0.0, 0.3]), "XYZ")  # Y-up cm -> Z-up m, turned
    world[:3, 3] = [2.0, -1.0, 0.5]
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP) @ world[:3, :3].T + world[:3, 3]
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    new_r, new_t = solve_pose(motion.skeleton, np.roll(r, 30, 0), np.roll(t, 30, 0), truth, resolved, world)
    again = skeleton_model_positions(motion.skeleton, new_r, new_t, CMU_BVH_JOINT_MAP) @ world[:3, :3].T + world[:3, 3]
    assert np.abs(again - truth).max() < 1e-5  # metres: 1e-3 cm


def test_twist_that_positions_cannot_see_is_kept(cmu_dir):
    """The forearm has one target (the wrist): the solve swings it, and keeps the original twist."""
    motion, t, r = _take(cmu_dir, "02_05.bvh.gz")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    target = truth.copy()
    hand = MODEL_JOINTS.index("rHand")
    target[:, hand : hand + 2] += np.array([0.0, 3.0, 0.0])  # move the wrist (and hand end) up 3 cm
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    new_r, _ = solve_pose(motion.skeleton, r, t, target, resolved)
    j = motion.skeleton.index("rForeArm")
    delta = np.swapaxes(r[:, j], -1, -2) @ new_r[:, j]  # change of the forearm's local rotation
    # rotation axis of the change must be perpendicular to the bone (a pure swing, no twist)
    axis = np.stack(
        [delta[:, 2, 1] - delta[:, 1, 2], delta[:, 0, 2] - delta[:, 2, 0], delta[:, 1, 0] - delta[:, 0, 1]], -1
    )
    bone = motion.skeleton.offsets[motion.skeleton.index("rHand")]
    moved = np.linalg.norm(axis, axis=-1) > 1e-6
    cos = np.abs(axis[moved] @ bone) / np.linalg.norm(axis[moved], axis=-1) / np.linalg.norm(bone)
    assert moved.mean() > 0.9 and cos.max() < 1e-6


def test_missing_targets_leave_their_bones_as_they_were(cmu_dir):
    motion, t, r = _take(cmu_dir, "09_01.bvh")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    target = truth + np.array([1.0, 0.0, 0.0])
    left_arm = [MODEL_JOINTS.index(n) for n in ("lForeArm", "lHand", "lHand_end")]
    target[:, left_arm] = np.nan
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    new_r, new_t = solve_pose(motion.skeleton, r, t, target, resolved)
    for name in ("lShldr", "lForeArm", "lHand"):
        j = motion.skeleton.index(name)
        np.testing.assert_allclose(new_r[:, j], r[:, j], atol=1e-12)
    got = skeleton_model_positions(motion.skeleton, new_r, new_t, CMU_BVH_JOINT_MAP)
    others = [j for j in range(22) if j not in left_arm]
    assert np.abs(got[:, others] - target[:, others]).max() < 1e-3


@pytest.mark.parametrize("mode", ["QUATERNION", "XYZ", "YXZ", "ZXY", "ZYX"])
def test_solved_rotations_in_any_mode_without_flips(cmu_dir, mode):
    motion, t, r = _take(cmu_dir, "05_16.bvh.gz")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    noisy = truth + np.random.default_rng(2).normal(0, 0.3, truth.shape)
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    new_r, _ = solve_pose(motion.skeleton, r, t, project_bone_lengths(noisy, bone_lengths(truth[:1])[0]), resolved)
    for name in ("hip", "chest", "rForeArm", "lThigh"):
        j = motion.skeleton.index(name)
        original = rotations_to_mode(r[:, j], mode)
        original = np.unwrap(original, axis=0) if mode != "QUATERNION" else original
        values = rotations_to_mode(new_r[:, j], mode, reference=original)
        np.testing.assert_allclose(mode_to_rotations(values, mode), new_r[:, j], atol=1e-9)
        # no flips or wraps: a flipped Euler triple or quaternion sign lies about pi (or 2 pi) away from the
        # original, while 3 mm of noise moves a bone by a few degrees (tens near gimbal lock)
        assert np.abs(values - original).max() < 1.2, name
        if mode == "QUATERNION":
            assert (np.sum(values * original, axis=1) > 0).all()


def test_euler_reference_removes_a_360_degree_wrap():
    angles = np.stack([np.linspace(-3.0, 3.5, 50), np.zeros(50), np.zeros(50)], -1)  # passes +180 degrees
    values = matrix_to_euler(euler_to_matrix(angles, "XYZ"), "XYZ", reference=angles)
    np.testing.assert_allclose(values, angles, atol=1e-9)


def test_targets_missing_in_some_frames_do_not_make_the_pose_jump(cmu_dir):
    motion, t, r = _take(cmu_dir, "02_01.bvh")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    target = truth.copy()  # reachable targets: a drop-out must change nothing
    target[100, MODEL_JOINTS.index("abdomen")] = np.nan  # one target of the hip lost in one frame
    target[150:160, MODEL_JOINTS.index("lThigh")] = np.nan
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    new_r, _ = solve_pose(motion.skeleton, r, t, target, resolved)
    hip = motion.skeleton.index("hip")
    assert _angle_between(new_r[:, hip], r[:, hip]).max() < 1e-4  # degrees: the pose stays put
    got = skeleton_model_positions(motion.skeleton, new_r, t, CMU_BVH_JOINT_MAP)
    assert np.nanmax(np.abs(got - truth)) < 1e-3


def test_a_symmetric_rig_does_not_switch_sides_between_frames(cmu_dir):
    """With the spine shortened, the thighs are the hip's longest targets and tie: the fit must not
    flip between them from frame to frame (a per-frame 'aim the longest' would)."""
    motion, t, r = _take(cmu_dir, "02_01.bvh")
    skel = motion.skeleton
    offsets = skel.offsets.copy()
    offsets[skel.index("abdomen")] *= 0.2
    from dataclasses import replace

    short = replace(skel, offsets=offsets, tail_offsets=skel.tail_offsets)
    truth = skeleton_model_positions(short, r, t, CMU_BVH_JOINT_MAP)
    target = truth + np.array([0.0, 0.0, 1.5]) * np.linspace(0, 1, len(truth))[:, None, None]  # a smooth bias
    target[:, 0] = truth[:, 0]
    resolved = CMU_BVH_JOINT_MAP.resolve(skel.joint_names)
    new_r, _ = solve_pose(short, r, t, target, resolved)
    hip = skel.index("hip")
    steps = _angle_between(new_r[:-1, hip], new_r[1:, hip])
    own = _angle_between(r[:-1, hip], r[1:, hip])
    assert steps.max() < own.max() + 0.5


def test_axis_angle_keeps_the_sign_of_the_original_keys():
    from eld_blender.core.geometry import mode_to_rotations, rotations_to_mode

    original = np.array([[-0.3, 1.0, 0.0, 0.0], [0.2, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, -1.0]])
    back = rotations_to_mode(mode_to_rotations(original, "AXIS_ANGLE"), "AXIS_ANGLE", original)
    np.testing.assert_allclose(back, original, atol=1e-12)


def test_a_lost_knee_is_fitted_between_the_seen_hip_and_ankle(cmu_dir):
    """The model's guess for a missing knee is off; the seen hip and ankle are right. Enforcing the
    rest lengths must move the guessed knee, not drag the seen ankle and foot after it (which the
    exact pass alone, ``sweeps=0``, does)."""
    motion, t, r = _take(cmu_dir, "02_01.bvh")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)
    rest = bone_lengths(truth[:1])[0]
    knee = MODEL_JOINTS.index("rShin")
    below = [MODEL_JOINTS.index(n) for n in ("rFoot", "rFoot_end")]
    guessed = truth.copy()
    guessed[:, knee] += np.array([4.0, -3.0, 5.0])  # cm, a 7 cm miss
    lost = np.zeros(truth.shape[:2], bool)
    lost[:, knee] = True
    fitted = project_bone_lengths(guessed, rest, free=lost)
    dragged = project_bone_lengths(guessed, rest, free=lost, sweeps=0)
    np.testing.assert_allclose(bone_lengths(fitted), np.broadcast_to(rest, (len(truth), 22)), atol=1e-9)
    assert rmse_cm(fitted[:, below], truth[:, below]) < 0.3  # the seen ankle and toe stay put
    assert rmse_cm(dragged[:, below], truth[:, below]) > 0.8  # measured 1.09 cm
    assert rmse_cm(fitted[:, [knee]], truth[:, [knee]]) < rmse_cm(guessed[:, [knee]], truth[:, [knee]])
    others = [j for j in range(22) if j != knee and j not in below]
    assert np.abs(fitted[:, others] - truth[:, others]).max() < 0.02  # the rest of the body all but untouched


def test_projection_leaves_its_input_as_it_was():
    """A one-frame take, and one laid out as forward kinematics returns it (frames innermost), come
    back projected without the projection writing into the caller's array."""
    rng = np.random.default_rng(0)
    rest = np.full(22, 10.0)
    for take in (rng.normal(size=(1, 22, 3)) * 30.0, np.transpose(rng.normal(size=(22, 3, 50)) * 30.0, (2, 0, 1))):
        before = take.copy()
        projected = project_bone_lengths(take, rest)
        assert np.array_equal(take, before)
        np.testing.assert_allclose(bone_lengths(projected)[:, 1:], 10.0, rtol=1e-9)


def test_relaxation_leaves_nan_joints_alone():
    positions = np.random.default_rng(2).normal(size=(50, 22, 3)) * 20
    positions[7, 5] = np.nan
    free = np.zeros((50, 22), bool)
    free[:, 10:14] = True
    out = project_bone_lengths(positions, np.full(22, 10.0), free=free)
    assert np.isnan(out[7, 5]).all() and np.isfinite(np.delete(out, 5, axis=1)).all()
    lengths = bone_lengths(out)
    np.testing.assert_allclose(lengths[:7, 1:], 10.0, atol=1e-9)  # the other frames: every bone at rest


def _turned_about(point, top, bottom, degrees):
    """``point`` (frames, 3) turned about the line from ``top`` to ``bottom`` (Rodrigues)."""
    axis = (bottom - top) / np.linalg.norm(bottom - top, axis=-1, keepdims=True)
    v, angle = point - top, np.radians(degrees)
    along = np.sum(v * axis, axis=-1, keepdims=True) * axis
    return top + along + (v - along) * np.cos(angle) + np.cross(axis, v) * np.sin(angle)


@pytest.mark.parametrize("take", ["02_01.bvh", "135_martial-acrnn04.bvh.gz"])
def test_a_knee_lost_between_seen_frames_turns_as_it_did_there(cmu_dir, take):
    """A model's guess for a lost knee turned 50 degrees about the hip-ankle line (a half-second
    gap on a walk and on a martial-arts take) is put back where the thigh and shin place it at the
    turn of the frames either side: near the truth, the bone lengths kept, nothing else moved."""
    motion, t, r = _take(cmu_dir, take)
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)[:600]
    rest = bone_lengths(truth[:1])[0]
    hip, knee, ankle = (MODEL_JOINTS.index(n) for n in ("lThigh", "lShin", "lFoot"))
    lost = np.zeros(truth.shape[:2], bool)
    lost[200:260, knee] = True
    guessed = truth.copy()
    guessed[lost[:, knee], knee] = _turned_about(truth[200:260, knee], truth[200:260, hip], truth[200:260, ankle], 50)
    placed = place_lost_knees(guessed, lost, rest)
    off, before = (
        rmse_cm(placed[200:260, [knee]], truth[200:260, [knee]]),
        rmse_cm(guessed[200:260, [knee]], truth[200:260, [knee]]),
    )
    assert before > 8 and off < 1.5 and off < 0.15 * before, (off, before)  # measured 0.93, 0.92 of 9.4, 12.6 cm
    np.testing.assert_allclose(
        bone_lengths(placed)[200:260, [knee, ankle]], np.broadcast_to(rest[[knee, ankle]], (60, 2)), atol=1e-6
    )
    assert np.array_equal(np.delete(placed, knee, axis=1), np.delete(guessed, knee, axis=1))
    assert np.array_equal(placed[~lost[:, knee], knee], guessed[~lost[:, knee], knee])


def test_a_knee_is_left_as_guessed_where_it_was_never_seen_or_its_ankle_is_lost(cmu_dir):
    """No seen frame to carry the turn from (none, or only straight ones), or no seen ankle to place
    it against: the guess stays. Further than KNEE_TURN_HELD_S from a seen frame, too."""
    motion, t, r = _take(cmu_dir, "02_01.bvh")
    truth = skeleton_model_positions(motion.skeleton, r, t, CMU_BVH_JOINT_MAP)[:300]
    rest = bone_lengths(truth[:1])[0]
    knee, ankle = MODEL_JOINTS.index("lShin"), MODEL_JOINTS.index("lFoot")
    guessed = truth + np.random.default_rng(3).normal(size=truth.shape)
    never = np.zeros(truth.shape[:2], bool)
    never[:, knee] = True
    assert np.array_equal(place_lost_knees(guessed, never, rest), guessed)
    with_ankle = np.zeros(truth.shape[:2], bool)
    with_ankle[100:150, [knee, ankle]] = True
    assert np.array_equal(place_lost_knees(guessed, with_ankle, rest), guessed)
    straight = guessed.copy()  # seen only straight (the knee on the hip-ankle line): no turn to carry
    straight[:, knee] = (straight[:, MODEL_JOINTS.index("lThigh")] + straight[:, ankle]) / 2
    gap = np.zeros(truth.shape[:2], bool)
    gap[100:150, knee] = True
    straight[100:150, knee] = guessed[100:150, knee]
    assert np.array_equal(place_lost_knees(straight, gap, rest), straight)
    elbow = np.zeros(truth.shape[:2], bool)
    elbow[100:150, MODEL_JOINTS.index("lForeArm")] = True  # arms keep the model's guess (see KNEE_CHAINS)
    assert np.array_equal(place_lost_knees(guessed, elbow, rest), guessed)
    long = np.zeros(truth.shape[:2], bool)
    long[10:, knee] = True  # seen in the first 10 frames only
    placed = place_lost_knees(guessed, long, rest, fps=120.0)
    held = int(KNEE_TURN_HELD_S * 120)
    changed = np.flatnonzero(np.any(placed[:, knee] != guessed[:, knee], axis=-1))
    assert changed.min() == 10 and 0.9 * held < changed.max() - 9 <= held  # some frames may give no facing


@pytest.mark.parametrize("fps, most_cm", [(30.0, 1.5), (120.0, 0.8)])  # measured 1.17 and 0.60 (2.05, 0.63 before)
def test_the_cleanup_turns_a_lost_knee_as_the_frames_either_side_do(cmu_dir, fps, most_cm):
    """The add-on's cleanup of a walk with 1 cm jitter and the knee lost for half a second: the
    knee it gives back is where place_lost_knees puts it, within ``most_cm`` of the truth."""
    from eld_blender.core.cmu import take_model_positions
    from eld_blender.core.protocols import positions_at_rate
    from eld_blender.inference import load_model

    truth, _ = take_model_positions(cmu_dir / "02_01.bvh")
    truth = positions_at_rate(truth, fps)
    rest = bone_lengths(truth[:1])[0]
    knee = MODEL_JOINTS.index("lShin")
    noisy = add_jitter_cm(truth, 1.0, np.random.default_rng(0))
    lost = np.zeros(truth.shape[:2], bool)
    lost[int(fps) : int(fps) + int(fps / 2), knee] = True
    noisy[lost] = np.nan
    cleaned, share, _ = load_model("eld").gated_denoise(noisy, lost, rest, fps=fps)
    assert share == 1.0 and np.abs(place_lost_knees(cleaned, lost, rest) - cleaned).max() < 1e-9
    assert rmse_cm(cleaned[lost[:, knee]][:, [knee]], truth[lost[:, knee]][:, [knee]]) < most_cm


@pytest.mark.parametrize("take, most_cm", [("02_01.bvh", 1.0), ("09_01.bvh", 3.0), ("05_03.bvh", 6.0)])
def test_a_knee_never_seen_is_put_where_its_bones_reach_bent_the_way_the_body_faces(cmu_dir, take, most_cm):
    """The model's input for a knee lost in every frame (the gap-120 protocol): a walk's, a run's and
    a dance's left knee placed from the seen hip and ankle (measured 0.33, 2.11 and 4.60 cm off; at
    the hip, where a zero fill puts it, 36.8), its thigh and shin at their lengths, nothing else moved."""
    truth = take_model_positions(cmu_dir / take)[0]
    rest = bone_lengths(truth[:1])[0]
    hip, knee, ankle = (MODEL_JOINTS.index(n) for n in ("lThigh", "lShin", "lFoot"))
    holed = truth.copy()
    holed[:, knee] = np.nan
    placed = place_unseen_knees(holed, rest)
    assert rmse_cm(placed[:, [knee]], truth[:, [knee]]) < most_cm
    np.testing.assert_allclose(
        bone_lengths(placed)[:, [knee, ankle]], np.broadcast_to(rest[[knee, ankle]], (len(truth), 2))
    )
    assert np.array_equal(np.delete(placed, knee, axis=1), np.delete(truth, knee, axis=1))
    assert np.array_equal(place_unseen_knees(truth, rest), truth)  # a knee that is there is kept
    holed[:50, ankle] = np.nan  # no ankle to reach for: the knee stays unknown there
    assert np.isnan(place_unseen_knees(holed, rest)[:50, knee]).all()
    gap = truth.copy()
    gap[100:160, knee] = np.nan  # seen elsewhere: its gap is the fill's to bridge, not this
    assert np.array_equal(place_unseen_knees(gap, rest), gap, equal_nan=True)


def _kabsch(have, want):
    """The least-squares rotation by SVD (reflections excluded), and the singular values, per frame."""
    covariance = np.einsum("tfa,tfb->fab", have, want)
    u, singular, vt = np.linalg.svd(covariance)
    flip = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    v = np.swapaxes(vt, 1, 2) * np.stack([np.ones_like(flip), np.ones_like(flip), flip], axis=-1)[:, None]
    return v @ np.swapaxes(u, 1, 2), singular


def test_least_squares_rotation_is_kabschs_rotation_where_it_is_well_posed():
    """Horn's method as the solver runs it gives Kabsch's SVD rotation (to rounding) for 2 and 3
    targets, noisy or not, a reflected set included (the best rotation, not the mirror), and says
    which frames are well posed as the singular values do."""
    rng = np.random.default_rng(3)
    frames = 2000
    turns = euler_to_matrix(rng.uniform(-np.pi, np.pi, (frames, 3)), "XYZ")
    for targets in (2, 3):
        have = rng.normal(size=(targets, frames, 3)) * 20.0
        want = np.einsum("fij,tfj->tfi", turns, have) + rng.normal(size=have.shape) * rng.uniform(0, 5, (1, frames, 1))
        want[:, :100] *= -1.0  # mirrored: the best proper rotation is still asked for
        have[:, 100:150] = have[:1, 100:150] * rng.uniform(0.5, 2.0, (targets, 50, 1))  # on one line: not well posed
        want[:, 150:160] = have[:, 150:160] = 0.0  # nothing: not well posed
        expected, singular = _kabsch(have, want)
        rotation, well_posed = least_squares_rotation(np.transpose(have, (0, 2, 1)), np.transpose(want, (0, 2, 1)))
        rotation = np.transpose(rotation, (2, 0, 1))
        assert np.array_equal(well_posed, singular[:, 1] > WELL_POSED * np.maximum(singular[:, 0], 1e-12))
        assert not well_posed[100:160].any() and well_posed[160:].mean() > 0.9
        np.testing.assert_allclose(rotation[well_posed], expected[well_posed], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            rotation @ np.swapaxes(rotation, 1, 2), np.broadcast_to(np.eye(3), rotation.shape), atol=1e-12
        )
        np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-12)
