"""Reduce Keys (core.keys): fewer keys, every model joint within the tolerance, on real CMU takes."""

import numpy as np
import pytest

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.geometry import rotations_to_mode
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP
from eld_blender.core.keys import kept_frames, played_from, reduced_keys, slopes_of
from eld_blender.core.protocols import motion_at_rate
from eld_blender.core.skeleton import local_transforms


def test_the_take_played_from_kept_keys_passes_through_them_and_is_exact_for_smooth_curves():
    values = np.array([[0.0], [5.0], [1.0], [3.0], [9.0]])
    played = played_from(values, slopes_of(values), np.array([0, 2, 4]))
    np.testing.assert_allclose(played[[0, 2, 4], 0], [0.0, 1.0, 9.0])
    t = np.arange(40.0)
    quadratic = (0.3 * t**2 - 2.0 * t + 1.0)[:, None]
    np.testing.assert_allclose(played_from(quadratic, slopes_of(quadratic), np.array([0, 39])), quadratic, atol=1e-9)


def test_a_smooth_curve_keeps_its_ends_and_a_corner_keeps_keys_at_the_corner():
    def along_x(frames, v):
        return np.stack([v, 0 * v, 0 * v], axis=-1)

    t = np.arange(60.0)
    keep, error = kept_frames((0.01 * t**2)[:, None], along_x, 1e-6)
    assert keep.sum() == 2 and error < 1e-9
    corner = np.abs(t - 20.0)[:, None]
    keep, error = kept_frames(corner, along_x, 0.01)
    assert error <= 0.01 and keep[19:22].any() and keep.sum() < 12


def _kept_frames_measuring_every_frame(values, joints_of, tolerance):
    """The refinement as first written: every round plays and measures the whole take."""
    n = len(values)
    slopes, keep, frames = slopes_of(values), np.zeros(n, dtype=bool), np.arange(n)
    keep[[0, n - 1]] = True
    target = joints_of(frames, values)
    while True:
        kept = np.flatnonzero(keep)
        error = np.linalg.norm(joints_of(frames, played_from(values, slopes, kept)) - target, axis=-1).max(axis=1)
        if not (error > tolerance).any():
            return keep, float(error.max())
        segment = np.searchsorted(kept, frames, side="right") - 1
        score = np.where(error > tolerance, error, -1.0)
        order = np.lexsort((-score, segment))
        worst = order[np.r_[True, segment[order][1:] != segment[order][:-1]]]
        keep[worst[score[worst] > 0]] = True


def test_measuring_only_the_spans_that_gained_a_key_keeps_the_same_frames(cmu_dir, monkeypatch):
    """On a real take, in blocks smaller than it, on one thread or two: the frames kept and the
    error are those of measuring every frame in every round."""
    import eld_blender.core.keys as keys

    skeleton, rotations, translations, resolved, in_mode = _take(cmu_dir, "02_05", 120.0, "QUATERNION")
    values = np.concatenate([in_mode[k] for k in in_mode], axis=1)
    bones = list(in_mode)
    calls = []

    def joints_of(frames, played):
        from eld_blender.core.cleanup import model_joint_positions
        from eld_blender.core.geometry import mode_to_rotations

        calls.append(len(frames))
        rot = np.array(rotations[frames])
        for i, k in enumerate(bones):
            rot[:, k] = mode_to_rotations(played[:, 4 * i : 4 * i + 4], "QUATERNION")
        return model_joint_positions(skeleton, rot, translations[frames], resolved)

    monkeypatch.setattr(keys, "MEASURE_FRAMES", 500)
    keep, error = kept_frames(values, joints_of, 0.3)
    blocks, calls[:] = list(calls), []
    expected_keep, expected_error = _kept_frames_measuring_every_frame(values, joints_of, 0.3)
    np.testing.assert_array_equal(keep, expected_keep)
    assert error == expected_error
    print(f"frames measured: {sum(blocks)} in blocks of at most {max(blocks)}, against {sum(calls)}")
    assert max(blocks) <= 500 and sum(blocks) < 0.8 * sum(calls)
    side_by_side = kept_frames(values, joints_of, 0.3, threads=2)  # blocks measured on two threads
    np.testing.assert_array_equal(side_by_side[0], expected_keep)
    assert side_by_side[1] == expected_error


def _take(cmu_dir, name: str, fps: float, mode: str):
    motion = motion_at_rate(read_bvh(next(cmu_dir.glob(f"{name}.bvh*"))).frames(CMU_LEAD_IN_FRAMES), fps)
    translations, rotations = local_transforms(motion)
    skeleton = motion.skeleton
    resolved = CMU_BVH_JOINT_MAP.resolve(skeleton.joint_names)
    bones = sorted({int(b) for b in resolved.bone_index[resolved.mapped]})
    in_mode = {k: rotations_to_mode(rotations[:, k], mode) for k in bones}
    return skeleton, rotations, translations, resolved, in_mode


# (take, rate, rotation mode, tolerance, the share of frames it must at most keep)
CASES = [
    ("02_01", 120.0, "QUATERNION", 0.1, 0.97),
    ("02_01", 120.0, "QUATERNION", 1.0, 0.4),
    ("135_martial-acrnn03", 60.0, "ZXY", 0.1, 0.8),
    ("135_martial-acrnn03", 60.0, "ZXY", 1.0, 0.4),
    ("14_12", 30.0, "XYZ", 1.0, 0.7),
]


@pytest.mark.parametrize(("name", "fps", "mode", "tolerance_cm", "most_kept"), CASES)
def test_reduced_keys_keep_every_joint_within_the_tolerance_with_fewer_keys(
    cmu_dir, name, fps, mode, tolerance_cm, most_kept
):
    skeleton, rotations, translations, resolved, in_mode = _take(cmu_dir, name, fps, mode)
    modes = tuple(mode for _ in skeleton.joint_names)
    keep, error = reduced_keys(skeleton, modes, rotations, translations, in_mode, [0], resolved, None, tolerance_cm)
    # played back independently: Hermite (Bezier) channels between the kept keys, then forward kinematics
    from eld_blender.core.cleanup import model_joint_positions
    from eld_blender.core.geometry import mode_to_rotations

    kept = np.flatnonzero(keep)
    played = np.array(rotations)
    for k, values in in_mode.items():
        played[:, k] = mode_to_rotations(played_from(values, slopes_of(values), kept), mode)
    moved = np.array(translations)
    moved[:, 0] = played_from(translations[:, 0], slopes_of(translations[:, 0]), kept)
    truth = model_joint_positions(skeleton, rotations, translations, resolved)
    worst = np.linalg.norm(model_joint_positions(skeleton, played, moved, resolved) - truth, axis=-1).max()
    print(
        f"{name} at {fps:g} fps, {mode}, {tolerance_cm} cm: {keep.mean():.0%} of the frames kept, worst {worst:.3f} cm"
    )
    assert worst <= tolerance_cm + 1e-9 and abs(worst - error) < 1e-9
    assert keep[0] and keep[-1] and keep.mean() < most_kept
