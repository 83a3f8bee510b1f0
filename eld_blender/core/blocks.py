"""Long takes are worked through in blocks of frames, and the blocks are shared among threads.

Blocks keep the temporaries of the pose stages bounded (a 100,000-frame take would otherwise hold
several GB of rotation matrices at once). Every frame of a block is independent of the others, and
numpy lets go of the GIL inside its loops, so blocks run side by side on the cores.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

#: Most frames in one block.
CHUNK_FRAMES = 4096
#: Fewest frames in a block worth a thread of its own: below it, the per-joint Python work of a
#: block costs more than a second core saves.
MIN_THREAD_FRAMES = 1024
#: Most threads on blocks at once: each holds one block's temporaries, so this bounds the memory.
MAX_BLOCK_THREADS = 4

B = TypeVar("B")
T = TypeVar("T")


def worker_count(threads: int, limit: int = MAX_BLOCK_THREADS) -> int:
    """Threads to use: ``threads``, or every core for 0; at most ``limit`` (0: no limit)."""
    count = int(threads) if threads > 0 else (os.cpu_count() or 1)
    return min(count, limit) if limit > 0 else count


def frame_blocks(
    n_frames: int,
    threads: int = 1,
    most: int = CHUNK_FRAMES,
    fewest: int = MIN_THREAD_FRAMES,
    limit: int = MAX_BLOCK_THREADS,
) -> list[slice]:
    """Consecutive blocks covering ``n_frames`` (or any other rows): at most ``most`` each, of
    equal size, and, when they are shared among threads, a multiple of the threads used, so that
    the threads finish together; threads are used only where each gets ``fewest`` rows or more."""
    count = max(1, -(-n_frames // most))
    parallel = min(worker_count(threads, limit), n_frames // max(1, fewest))
    if parallel > 1:
        count = -(-count // parallel) * parallel
    edges = np.linspace(0, n_frames, count + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def map_blocks(
    work: Callable[[B], T], blocks: Sequence[B], threads: int = 1, limit: int = MAX_BLOCK_THREADS
) -> list[T]:
    """``[work(block) for block in blocks]``, the blocks shared among up to ``threads`` threads
    (at most ``limit``; a block is a slice of frames, or its number)."""
    workers = min(worker_count(threads, limit), len(blocks))
    if workers <= 1:
        return [work(block) for block in blocks]
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="eld-block") as pool:
        return list(pool.map(work, blocks))
