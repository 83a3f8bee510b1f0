"""One cleanup of a real take without Blender: the operator's pure path."""

import numpy as np
import pytest

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cleanup import Z_UP_TO_Y_UP, CleanupError, clean_take, model_joint_positions
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.corruption import add_jitter_cm
from eld_blender.core.geometry import solve_pose
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP, JointMap
from eld_blender.core.metrics import rmse_cm
from eld_blender.core.options import DenoiseOptions
from eld_blender.core.skeleton import local_transforms
from eld_blender.inference import load_model

# BVH (Y up) as a Blender rig (Z up): the root frame turned by the inverse of Z_UP_TO_Y_UP
Y_UP_TO_Z_UP = np.eye(4)
Y_UP_TO_Z_UP[:3, :3] = Z_UP_TO_Y_UP.T


@pytest.fixture(scope="module")
def noisy_take(cmu_dir):
    motion = read_bvh(cmu_dir / "02_01.bvh").frames(CMU_LEAD_IN_FRAMES)
    translations, rotations = local_transforms(motion)
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    truth = model_joint_positions(motion.skeleton, rotations, translations, resolved)
    jittered = add_jitter_cm(truth, 1.0, np.random.default_rng(0))
    noisy_rot, noisy_trans = solve_pose(motion.skeleton, rotations, translations, jittered, resolved)
    return motion.skeleton, noisy_rot, noisy_trans, resolved, truth


class IdentityModel:
    """A stand-in that returns its input: the cleanup must then change nothing."""

    def gated_denoise(self, positions, missing, rest_lengths, enforce_bone_lengths=True, fps=None, **_feet):
        return np.array(positions, dtype=float), 1.0, 1.0

    def body_scale(self, rest_lengths):
        return 1.0


def test_cleanup_with_the_shipped_model_reduces_the_error(noisy_take):
    skeleton, rot, trans, resolved, truth = noisy_take
    root = Y_UP_TO_Z_UP
    result = clean_take(skeleton, rot, trans, resolved, load_model("eld"), root_matrix=root)
    before = rmse_cm(result.original_positions, truth @ root[:3, :3].T)
    after = rmse_cm(result.cleaned_positions, truth @ root[:3, :3].T)
    assert after < 0.6 * before, (before, after)
    s = result.summary
    assert s["frames"] == len(truth) and s["joints_mapped"] == 22 and s["spikes_filled"] == 0
    assert 0.3 < s["mean_correction_cm"] < 3.0 and s["bone_length_error_after_cm"] < 1e-6


def test_identity_model_and_zero_strength_change_nothing(noisy_take):
    skeleton, rot, trans, resolved, _ = noisy_take
    for model, options in ((IdentityModel(), DenoiseOptions()), (load_model("eld"), DenoiseOptions(strength=0.0))):
        result = clean_take(skeleton, rot, trans, resolved, model, options)
        assert np.abs(result.cleaned_positions - result.original_positions).max() < 1e-6
        assert result.summary["max_correction_cm"] < 1e-6


@pytest.mark.parametrize("frames", [1, 2])
def test_a_take_of_one_or_two_frames_is_refused_as_the_operator_refuses_it(noisy_take, frames):
    skeleton, rot, trans, resolved, _ = noisy_take
    with pytest.raises(CleanupError, match=f"the take has {frames} frames, fewer than 3"):
        clean_take(skeleton, rot[:frames], trans[:frames], resolved, load_model("eld"))
    assert clean_take(skeleton, rot[:3], trans[:3], resolved, IdentityModel()).summary["frames"] == 3


def test_a_map_without_hips_is_refused(noisy_take):
    skeleton, rot, trans, _, _ = noisy_take
    partial = JointMap({k: v for k, v in CMU_BVH_JOINT_MAP.points.items() if k != "hip"})
    with pytest.raises(CleanupError, match="must map the hips"):
        clean_take(skeleton, rot, trans, partial.resolve(skeleton.joint_names), IdentityModel())


def test_missing_keys_without_fill_gaps_are_refused(noisy_take):
    skeleton, rot, trans, resolved, truth = noisy_take
    missing = np.zeros(truth.shape[:2], bool)
    missing[10:20, 5] = True
    with pytest.raises(CleanupError, match="10 frames have missing or NaN keys"):
        clean_take(
            skeleton, rot, trans, resolved, IdentityModel(), DenoiseOptions(fill_gaps=False), missing_keys=missing
        )


DO_NO_HARM_TAKES = ["02_01.bvh", "02_05.bvh.gz", "05_06.bvh.gz", "02_10.bvh.gz"]  # walk, boxing, dance, everyday


@pytest.mark.parametrize("fps", [24, 30, 60, 120])
def test_a_clean_take_keeps_its_motion_and_a_cleaned_take_is_not_cleaned_again(cmu_dir, fps):
    """Do no harm, on the test subjects' real takes at each rate: outside their capture glitches
    (found at 120 fps) and the few frames where it repairs a fault it found (a pop the capture left),
    a clean take changes by at most 0.05 cm RMS, and the cleaned result of a jittered one cleaned a
    second time changes by at most 0.05 cm."""
    from eld_blender.core.protocols import motion_at_rate
    from model_export.evaluate import glitches_at_rate

    model = load_model("eld")
    step = 120 // fps
    for name in DO_NO_HARM_TAKES:
        clean = read_bvh(cmu_dir / name).frames(CMU_LEAD_IN_FRAMES)
        clean = clean.frames(0, 1200 * step)  # at most 10 s
        motion = motion_at_rate(clean, float(fps))
        translations, rotations = local_transforms(motion)
        resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
        kept = clean_take(motion.skeleton, rotations, translations, resolved, model, fps=motion.fps)
        truth_120 = model_joint_positions(clean.skeleton, *local_transforms(clean)[::-1], resolved)
        glitches = glitches_at_rate(truth_120, float(fps))  # speeds: any axes will do
        repaired = kept.missing.any(axis=1) & ~glitches
        scored = ~glitches & ~repaired
        change = rmse_cm(kept.cleaned_positions[scored], kept.original_positions[scored])
        assert change <= 0.05 and kept.summary["jitter_share"] < 0.25, (name, change, kept.summary["jitter_cm"])
        if not glitches.any():  # next to a dance's solver spins, spikes are found in the spin's run-up too
            assert repaired.sum() <= 0.01 * len(repaired), (name, int(repaired.sum()))

        truth = kept.original_positions
        noisy_rot, noisy_trans = solve_pose(
            motion.skeleton, rotations, translations, add_jitter_cm(truth, 1.0, np.random.default_rng(1)), resolved
        )
        once = clean_take(motion.skeleton, noisy_rot, noisy_trans, resolved, model, fps=motion.fps)
        assert once.summary["jitter_share"] == 1.0
        scored &= ~once.missing.any(axis=1)  # a fault repaired: the clean take has it, the cleanup not
        assert rmse_cm(once.cleaned_positions[scored], truth[scored]) < rmse_cm(
            once.original_positions[scored], truth[scored]
        )
        again = clean_take(motion.skeleton, once.rotations, once.translations, resolved, model, fps=motion.fps)
        scored &= ~again.missing.any(axis=1)  # a spin the jitter hid in the first pass, repaired in the second
        assert scored.sum() >= 0.75 * len(scored), (name, int(scored.sum()), len(scored))  # 05_06: 79%, its spins
        second = rmse_cm(again.cleaned_positions[scored], once.cleaned_positions[scored])
        first = rmse_cm(once.cleaned_positions[scored], once.original_positions[scored])
        assert second <= 0.05, (name, second, first, again.summary["jitter_cm"], again.summary["jitter_share"])


@pytest.mark.parametrize("fps", [12.0, 250.0])
def test_a_rate_outside_the_range_is_refused(noisy_take, fps):
    skeleton, rot, trans, resolved, _ = noisy_take
    with pytest.raises(CleanupError, match="supports 23.976 to 240 fps"):
        clean_take(skeleton, rot, trans, resolved, IdentityModel(), fps=fps)


def test_the_summary_counts_the_planted_frames_of_each_foot_and_their_skate(noisy_take):
    """02_01 (a walk) with 1 cm of jitter: both feet planted on 40-70% of the frames, found on the
    cleaned take, and the cleanup does not make them slide more than the noisy take did."""
    skeleton, rot, trans, resolved, truth = noisy_take
    s = clean_take(skeleton, rot, trans, resolved, load_model("eld"), root_matrix=Y_UP_TO_Z_UP).summary
    for foot in ("left", "right"):
        assert 0.4 * len(truth) < s["foot_contact_frames"][foot] < 0.7 * len(truth), s["foot_contact_frames"]
    assert s["foot_skate_after_cm"] < s["foot_skate_before_cm"] < 0.5, s
    no_toe = JointMap({k: v for k, v in CMU_BVH_JOINT_MAP.points.items() if k != "lFoot_end"})
    unmapped = no_toe.resolve(skeleton.joint_names)  # a rig without a left toe: no feet in the summary
    assert "foot_contact_frames" not in clean_take(skeleton, rot, trans, unmapped, load_model("eld")).summary
