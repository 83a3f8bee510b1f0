"""The shared denoising pipeline: exact for an identity model, gap filling, heading turns."""

from dataclasses import replace

import numpy as np
import pytest

from eld_blender.core.cmu import take_model_positions
from eld_blender.core.corruption import gap_mask
from eld_blender.core.jointset import LEFT_KNEE, MODEL_JOINTS
from eld_blender.core.normalize import bone_lengths
from eld_blender.core.pipeline import (
    LEFT_HIP,
    RIGHT_HIP,
    PipelineSettings,
    denoise_positions,
    fill_missing,
    heading_yaw,
    heading_yaws,
    window_inputs,
    yaw_matrix,
)


def identity(windows):
    return windows[..., :66]


@pytest.fixture(scope="module")
def dance(cmu_dir):
    return take_model_positions(cmu_dir / "05_06.bvh.gz")[0]


@pytest.mark.parametrize("heading, root_track", [(False, False), (True, False), (True, True)])
@pytest.mark.parametrize("n_frames", [50, 120, 331])
def test_identity_model_returns_the_take(dance, heading, root_track, n_frames):
    take = dance[:n_frames]
    settings = PipelineSettings(heading=heading, mask_input=True, root_track=root_track)
    out = denoise_positions(take, np.zeros(take.shape[:2], bool), identity, settings, body_scale=1.1)
    np.testing.assert_allclose(out, take, atol=1e-4)  # float32 model space


@pytest.mark.parametrize("fps", [24.0, 30.0, 49.0])
def test_below_50_fps_the_take_is_cleaned_at_twice_its_rate_and_its_own_frames_come_back(dance, fps):
    """An identity model sees the take at twice its rate (its frames every other one, the model told
    the doubled rate) and the take comes back exactly; a missing joint is missing between its frames too."""
    from eld_blender.core.pipeline import upsample

    take = dance[:200]
    seen = []

    def identity_noting_rate(windows):
        seen.append(float(windows[0, 0, -1]))
        return windows[..., :66]

    settings = PipelineSettings(heading=True, mask_input=True, root_track=True, rate_input=True)
    out = denoise_positions(take, np.zeros(take.shape[:2], bool), identity_noting_rate, settings, fps=fps)
    np.testing.assert_allclose(out, take, atol=1e-4)
    assert seen and all(v == pytest.approx(np.log2(120.0 / (2 * fps))) for v in seen)
    mask = np.zeros(take.shape[:2], bool)
    mask[10:13, 5] = True
    up, lost = upsample(take, mask, 2)
    assert len(up) == 2 * len(take) - 1 and np.flatnonzero(lost[:, 5]).tolist() == list(range(19, 26))
    assert np.isnan(up[lost]).all() and np.isfinite(up[~lost]).all()
    np.testing.assert_array_equal(up[::2][~mask], take[~mask])


def test_a_long_take_below_50_fps_is_cleaned_in_blocks_that_agree_with_the_whole(dance, monkeypatch):
    """Blocks of frames with context either side bound the memory of the doubled take; their seams
    are where a window's context is still whole, so the result is the one of the take in one piece."""
    from eld_blender.core import pipeline

    take = np.concatenate([dance, dance[::-1], dance])[:2000]
    settings = PipelineSettings(heading=True, mask_input=True, root_track=True, rate_input=True)

    def smoothing(windows):  # a model whose answer depends on each frame's neighbours
        pose = windows[..., :66]
        return (pose + np.roll(pose, 1, axis=1) + np.roll(pose, -1, axis=1)) / 3.0

    whole = denoise_positions(take, np.zeros(take.shape[:2], bool), smoothing, settings, fps=30.0)
    monkeypatch.setattr(pipeline, "UPSAMPLE_BLOCK_FRAMES", 700)
    blocks = denoise_positions(take, np.zeros(take.shape[:2], bool), smoothing, settings, fps=30.0)
    assert np.abs(blocks - whole).max() < 0.5  # cm: the seams' windows start elsewhere, nothing else
    assert np.sqrt(np.mean((blocks - whole) ** 2)) < 0.05


def test_root_track_lets_the_model_move_the_root(dance):
    """With root_track, what the model returns in the root's channels is where the root goes."""
    take = dance[:300]
    settings = PipelineSettings(root_track=True)

    def lift(windows):  # a model that raises the root 12 cm (0.1 model units) and keeps the rest
        out = windows[..., :66].copy()
        out[..., 1] += 0.1
        return out

    out = denoise_positions(take, np.zeros(take.shape[:2], bool), lift, settings)
    np.testing.assert_allclose(out - take, np.broadcast_to([0.0, 12.0, 0.0], take.shape), atol=1e-4)


def test_heading_is_where_the_toes_point(cmu_dir):
    from eld_blender.core.jointset import MODEL_JOINTS

    walk = take_model_positions(cmu_dir / "09_12.bvh.gz")[0]  # forward, backward, sideways
    dance = walk
    toes = dance[:, MODEL_JOINTS.index("lFoot_end")] - dance[:, MODEL_JOINTS.index("lFoot")]
    toes += dance[:, MODEL_JOINTS.index("rFoot_end")] - dance[:, MODEL_JOINTS.index("rFoot")]
    for start in range(0, len(dance) - 120, 120):
        window = slice(start, start + 120)
        yaw = heading_yaw(dance[window])
        feet = toes[window].mean(axis=0)
        feet_yaw = np.arctan2(feet[0], feet[2])
        assert abs(np.angle(np.exp(1j * (yaw - feet_yaw)))) < np.radians(25)


def test_heading_turn_faces_the_hips_forward(dance):
    for start in range(0, len(dance) - 120, 97):
        window = dance[start : start + 120] - dance[start : start + 120, :1]
        turned = np.einsum("ab,tjb->tja", yaw_matrix(heading_yaw(window)), window)
        assert abs(heading_yaw(turned)) < 1e-9


def test_heading_yaws_are_each_windows_heading_with_or_without_its_hips(dance):
    windows = np.stack([dance[start : start + 120] for start in range(0, len(dance) - 120, 100)])
    windows[1, 7:30, LEFT_HIP] = np.nan  # hips lost for a while: the seen frames decide
    windows[2, :, RIGHT_HIP] = np.nan  # never seen: no turn
    expected = np.array([heading_yaw(w) for w in windows])
    np.testing.assert_array_equal(heading_yaws(windows), expected)
    assert expected[2] == 0.0 and expected[1] != 0.0


def test_fill_modes_and_mask_channels(dance):
    mask = gap_mask(len(dance), 22, LEFT_KNEE, 30, np.random.default_rng(0))
    holed = np.where(mask[..., None], np.nan, dance)
    filled = fill_missing(holed, mask, "interpolate")
    assert np.isfinite(filled).all()
    assert np.abs(filled[mask] - dance[mask]).mean() < 5.0  # a 30-frame knee gap bridged linearly, cm
    zero = fill_missing(holed, mask, "zero")
    assert np.isnan(zero[mask]).all()
    inputs, _ = window_inputs(holed, mask, PipelineSettings(mask_input=True, fill="zero"))
    assert inputs.shape[-1] == 88 and np.isfinite(inputs).all()
    frames = np.flatnonzero(mask[:120, LEFT_KNEE])
    assert (inputs[0, frames, 66 + LEFT_KNEE] == 1).all() and (inputs[0, frames, 3 * LEFT_KNEE] == 0).all()


def test_with_the_knee_prior_a_knee_never_seen_goes_in_where_its_bones_reach(dance):
    """A knee lost in every frame goes into the model bent the way the body faces (still marked
    missing), not at the root as the zero fill leaves it; every other input is as without the
    prior, and a knee seen somewhere is filled along the chain as before."""
    lengths = bone_lengths(dance[:1])[0]
    settings = PipelineSettings(fill="chain", mask_input=True, heading=True, reference_bone_lengths_cm=tuple(lengths))
    prior = replace(settings, knee_prior=True)
    never = np.zeros(dance.shape[:2], bool)
    never[:, LEFT_KNEE] = True
    holed = np.where(never[..., None], np.nan, dance)
    plain, _ = window_inputs(holed, never, settings)
    placed, frames = window_inputs(holed, never, prior)
    knee = slice(3 * LEFT_KNEE, 3 * LEFT_KNEE + 3)
    assert (plain[..., knee] == 0).all() and (placed[..., 66 + LEFT_KNEE] == 1).all()
    truth, _ = window_inputs(dance, np.zeros_like(never), settings)
    off = np.linalg.norm(placed[..., knee] - truth[..., knee], axis=-1) * settings.coordinate_scale_cm
    at_zero = np.linalg.norm(truth[..., knee], axis=-1) * settings.coordinate_scale_cm
    assert np.sqrt(np.mean(off**2)) < 12.0 < np.sqrt(np.mean(at_zero**2))  # a dance: measured 9.3 cm off, 36.7 at 0
    assert np.array_equal(np.delete(placed, np.r_[knee], axis=-1), np.delete(plain, np.r_[knee], axis=-1))
    gap = gap_mask(len(dance), 22, LEFT_KNEE, 30, np.random.default_rng(0))
    seen_somewhere = np.where(gap[..., None], np.nan, dance)
    assert np.array_equal(window_inputs(seen_somewhere, gap, prior)[0], window_inputs(seen_somewhere, gap, settings)[0])
    bigger = replace(prior, fill="zero")  # a zero fill leaves the gap's knee at 0 with the prior too
    assert np.array_equal(
        window_inputs(seen_somewhere, gap, bigger)[0],
        window_inputs(seen_somewhere, gap, replace(bigger, knee_prior=False))[0],
    )
    # the reference body's lengths are scaled to the take's body: a body 1.5x as big goes in the same
    scaled, _ = window_inputs(1.5 * holed, never, prior, body_scale=1.5)
    np.testing.assert_allclose(scaled, placed, atol=1e-5)


def test_chain_fill_is_exact_for_a_body_that_only_translates(dance):
    """The offset of a lost joint from its parent is what is interpolated: a pose carried along a
    path is filled exactly, where interpolating world positions leaves the joint behind."""
    pose = dance[200]
    path = np.linspace(0.0, 300.0, 90)[:, None] * np.array([1.0, 0.0, 0.4])  # 3 m in 0.75 s
    take = pose[None] + path[:, None]
    mask = np.zeros(take.shape[:2], bool)
    mask[30:60, MODEL_JOINTS.index("rShin")] = True  # inside the take
    mask[50:, [MODEL_JOINTS.index("lThigh"), LEFT_KNEE]] = True  # a hip and its knee, to the end
    holed = np.where(mask[..., None], np.nan, take)
    chain = fill_missing(holed, mask, "chain")
    assert np.abs(chain - take).max() < 1e-9
    world = fill_missing(holed, mask, "interpolate")
    assert np.abs(world - take).max() > 100.0  # the held knee is left a metre behind


@pytest.mark.parametrize("take", ["09_01.bvh", "02_01.bvh"])
def test_chain_fill_carries_a_joint_lost_to_the_end_with_the_body(cmu_dir, take):
    """A right hip and knee lost for the last half second of a run or a walk (the take's end, so
    nothing to interpolate towards): the knee stays within 30 cm, and under half the error of holding
    its last world position."""
    positions = take_model_positions(cmu_dir / take)[0]
    knee = MODEL_JOINTS.index("rShin")
    mask = np.zeros(positions.shape[:2], bool)
    mask[-60:, [MODEL_JOINTS.index("rThigh"), knee]] = True
    holed = np.where(mask[..., None], np.nan, positions)
    errors = {
        mode: np.linalg.norm(fill_missing(holed, mask, mode)[-60:, knee] - positions[-60:, knee], axis=-1)
        for mode in ("chain", "interpolate")
    }
    assert errors["chain"].max() < 30.0
    assert errors["chain"].mean() < 0.5 * errors["interpolate"].mean()


def test_a_take_with_no_root_at_all_is_refused(dance):
    mask = np.zeros(dance.shape[:2], bool)
    mask[:, 0] = True
    with pytest.raises(ValueError, match="root"):
        fill_missing(dance, mask, "zero")
