"""Frame blocks shared among threads: the same result as one thread, block by block."""

import numpy as np
import pytest

from eld_blender.core.blocks import CHUNK_FRAMES, MIN_THREAD_FRAMES, frame_blocks, map_blocks
from eld_blender.core.bvh import read_bvh
from eld_blender.core.cleanup import clean_take
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP
from eld_blender.core.options import DenoiseOptions
from eld_blender.core.rotations import euler_to_matrix
from eld_blender.core.skeleton import Motion, local_transforms
from eld_blender.inference import load_model


@pytest.mark.parametrize("n_frames", [1, 100, 2047, 2048, 4096, 4097, 10_000, 100_000])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_blocks_cover_the_frames_evenly(n_frames, threads):
    blocks = frame_blocks(n_frames, threads)
    covered = np.concatenate([np.arange(b.start, b.stop) for b in blocks])
    np.testing.assert_array_equal(covered, np.arange(n_frames))
    sizes = [b.stop - b.start for b in blocks]
    assert max(sizes) <= CHUNK_FRAMES and max(sizes) - min(sizes) <= 1
    parallel = min(threads, n_frames // MIN_THREAD_FRAMES)
    if parallel > 1:  # every thread used has work, of at least MIN_THREAD_FRAMES, and they end together
        assert len(blocks) % parallel == 0 and min(sizes) >= MIN_THREAD_FRAMES
    else:
        assert len(blocks) == -(-n_frames // CHUNK_FRAMES)


def test_map_blocks_keeps_the_order_of_the_blocks():
    blocks = frame_blocks(10_000, 2)
    assert map_blocks(lambda b: (b.start, b.stop), blocks, 2) == [(b.start, b.stop) for b in blocks]


def test_cleanup_on_two_threads_gives_what_one_thread_gives(cmu_dir):
    take = read_bvh(cmu_dir / "02_01.bvh")
    long = Motion(take.skeleton, np.concatenate([take.channels] * 8), take.frame_time_s)  # 2,744 frames
    translations, rotations = local_transforms(long)
    resolved = CMU_BVH_JOINT_MAP.resolve(long.skeleton.joint_names)
    jitter = euler_to_matrix(np.random.default_rng(7).normal(0.0, 0.01, rotations.shape[:2] + (3,)), "XYZ")
    noisy = rotations @ jitter  # every bone turned a little, differently each frame
    assert len(frame_blocks(long.n_frames, 2)) == 2
    one, two = (
        clean_take(
            long.skeleton, noisy, translations, resolved, load_model("eld", threads), DenoiseOptions(threads=threads)
        )  # fmt: skip
        for threads in (1, 2)
    )
    assert np.abs(one.cleaned_positions - one.original_positions).max() > 0.1  # the model did change things
    np.testing.assert_allclose(two.cleaned_positions, one.cleaned_positions, atol=1e-3)
    np.testing.assert_allclose(two.rotations, one.rotations, atol=1e-5)
    np.testing.assert_allclose(two.translations, one.translations, atol=1e-3)
