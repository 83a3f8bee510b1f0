"""The CMU developer set (../shared/data/cmu): its index and model-joint positions per take.

Lead-in: frame 0 of every BVH take is the T-pose the conversion added, and the frames after it
are the conversion's blend out of that pose, not capture. Measured on all 60 takes: the fastest
joint moves at 10-34 m/s between file frames 1 and 5 in every take, and takes that begin standing
still (subject 14, the martial takes) still move at 2-5 m/s up to frame 8 and at about 0.1 m/s
after it. The AMC originals (07_04 and others) move at capture speed from their first frame.
:data:`CMU_LEAD_IN_FRAMES` frames are dropped.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .bvh import read_bvh
from .jointset import CMU_BVH_JOINT_MAP, JointMap, motion_model_positions


@dataclass(frozen=True)
class IndexEntry:
    path: str
    subject: str
    motion_type: str


def read_index(data_dir: str | os.PathLike) -> list[IndexEntry]:
    """Takes listed in ``index.csv`` (columns file, subject, motion_type); without one, every BVH file
    in the folder with subject from the name's prefix and motion type "unknown"."""
    data_dir = os.fspath(data_dir)
    index_path = os.path.join(data_dir, "index.csv")
    if os.path.exists(index_path):
        with open(index_path, newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
        return [IndexEntry(os.path.join(data_dir, r["file"]), r["subject"], r["motion_type"]) for r in rows]
    names = sorted(n for n in os.listdir(data_dir) if n.endswith((".bvh", ".bvh.gz")))
    return [IndexEntry(os.path.join(data_dir, n), n.split("_")[0], "unknown") for n in names]


#: The added T-pose and the conversion's seven blend frames after it.
CMU_LEAD_IN_FRAMES = 8


def take_model_positions(
    path: str | os.PathLike, joint_map: JointMap = CMU_BVH_JOINT_MAP, lead_in_frames: int = CMU_LEAD_IN_FRAMES
) -> tuple[npt.NDArray[np.float64], float]:
    """Model-joint world positions (frames, 22, 3) in cm of a CMU BVH take, and its fps, without
    the lead-in frames (see the module docstring)."""
    motion = read_bvh(path).frames(lead_in_frames)
    return motion_model_positions(motion, joint_map), motion.fps
