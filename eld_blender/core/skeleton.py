"""Skeletons, per-frame channels and forward kinematics (pure numpy).

One representation serves BVH, ASF/AMC and Blender armatures. Each joint has a frame; at rest
the frame of joint ``j`` sits at ``offsets[j]`` in its parent's frame, turned by
``rest_rotations[j]``. Per frame a joint adds a local translation and rotation, so

    world[j] = world[parent] @ [rest_rotations[j] | offsets[j]] @ T(translation[j]) @ R(rotation[j])

which is Blender's ``pose[b] = pose[parent] @ inv(rest[parent]) @ rest[b] @ T(loc) @ R(rot)``, and
for BVH (identity rest rotations) the usual ``pos[j] = pos[parent] + R_parent @ offset[j]``. BVH
position channels replace the offset instead (Blender's BVH importer does the same).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .rotations import euler_to_matrix, matmul_components


@dataclass(frozen=True)
class Skeleton:
    """A joint hierarchy in rest pose. Joints are stored parents first."""

    joint_names: tuple[str, ...]
    parents: npt.NDArray[np.int64]  # (joints,), -1 for a root
    offsets: npt.NDArray[np.float64]  # (joints, 3) rest position in the parent's frame, cm
    rest_rotations: npt.NDArray[np.float64]  # (joints, 3, 3) rest frame relative to the parent's frame
    rotation_orders: tuple[str, ...]  # per joint, Blender Euler order (first letter applied first)
    rotation_channels: npt.NDArray[np.int64]  # (joints, 3) channel column of the x, y, z angle, -1 if none
    position_channels: npt.NDArray[np.int64]  # (joints, 3) channel column of x, y, z position, -1 if none
    channel_names: tuple[str, ...]  # (channels,) "joint:Xrotation" style labels, file order
    tail_offsets: npt.NDArray[np.float64] = field(default=None)  # (joints, 3) bone tail in the joint's frame
    position_scale: float = 1.0  # file position-channel units -> cm (ASF "length 0.45": 2.54 / 0.45)

    def __post_init__(self) -> None:
        parents = np.asarray(self.parents)
        if np.any(parents >= np.arange(len(parents))):
            raise ValueError("joints must be stored parents first")
        if self.tail_offsets is None:
            object.__setattr__(self, "tail_offsets", default_tail_offsets(self.parents, self.offsets))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"skeleton has no joint named {name!r}") from None

    def children(self, joint: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == joint)]


def default_tail_offsets(parents: npt.NDArray[np.int64], offsets: npt.NDArray[np.float64]) -> npt.NDArray:
    """Tail of each joint's bone, as Blender's BVH importer places it: the one child's offset,
    the mean of several children's offsets, or 0.1 unit up along Y for a leaf without end site."""
    parents = np.asarray(parents)
    tails = np.zeros((len(parents), 3))
    for j in range(len(parents)):
        kids = np.flatnonzero(parents == j)
        if len(kids):
            tails[j] = np.mean(offsets[kids], axis=0)
        if np.linalg.norm(tails[j]) <= 1e-3:
            tails[j] = tails[j] + np.array([0.0, 0.1, 0.0])
    return tails


@dataclass(frozen=True)
class Motion:
    """A take: a skeleton and its per-frame channel values as written in the file."""

    skeleton: Skeleton
    channels: npt.NDArray[np.float64]  # (frames, channels); angles in degrees, positions in cm
    frame_time_s: float
    source: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.channels.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    def frames(self, start: int, stop: int | None = None) -> Motion:
        """A copy holding only frames [start, stop)."""
        return Motion(self.skeleton, self.channels[start:stop].copy(), self.frame_time_s, self.source)


def local_transforms(
    motion: Motion, dtype: npt.DTypeLike = np.float64, block_frames: int = 10_000
) -> tuple[npt.NDArray, npt.NDArray]:
    """Per-frame local translations (frames, joints, 3) and rotations (frames, joints, 3, 3), in
    ``dtype``, computed ``block_frames`` at a time (a long take's temporaries stay small)."""
    skel = motion.skeleton
    translations = np.empty((motion.n_frames, skel.n_joints, 3), dtype=dtype)
    rotations = np.empty((motion.n_frames, skel.n_joints, 3, 3), dtype=dtype)
    groups = {
        order: [j for j, o in enumerate(skel.rotation_orders) if o == order] for order in set(skel.rotation_orders)
    }
    has_pos = np.any(skel.position_channels >= 0, axis=1)
    for start in range(0, motion.n_frames, block_frames):
        block = slice(start, start + block_frames)
        channels = motion.channels[block]
        values = np.concatenate([channels, np.zeros((len(channels), 1))], axis=1)  # column -1 reads 0
        angles = np.deg2rad(values[:, skel.rotation_channels])  # (frames, joints, 3)
        for order, joints in groups.items():
            rotations[block, joints] = euler_to_matrix(angles[:, joints], order)
        positions = values[:, skel.position_channels] * skel.position_scale  # (frames, joints, 3)
        # An axis without a channel stays at the rest offset.
        positions = np.where(skel.position_channels[None] >= 0, positions, skel.offsets[None])
        # Position channels replace the rest offset (in the parent's frame): express them as a
        # translation in the joint's rest frame, which the rest rotation then carries.
        moved = ((positions - skel.offsets[None])[:, :, None, :] @ skel.rest_rotations)[:, :, 0]
        translations[block] = np.where(has_pos[None, :, None], moved, 0.0)
    return translations, rotations


def forward_kinematics(
    skeleton: Skeleton,
    rotations: npt.NDArray,  # (frames, joints, 3, 3) local rotations
    translations: npt.NDArray | None = None,  # (frames, joints, 3) local translations
    root_matrix: npt.NDArray | None = None,  # (4, 4) object/world transform applied on top
    joints: npt.NDArray[np.bool_] | None = None,  # (joints,) only these, each with its parent among them; the rest NaN
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """World joint positions (frames, joints, 3) and world frame rotations (frames, joints, 3, 3).

    Vectorised over frames; loops over joints in hierarchy order only.
    """
    n_frames, n_joints = rotations.shape[:2]
    # Component-major working arrays: a joint's rotations are (3, 3, frames) and its position (3,
    # frames), each component's frames side by side, so that the per-joint products are a few long
    # elementwise loops (rotations.matmul_components). The results are (frames, joints, ...) views.
    positions = np.empty((n_joints, 3, n_frames))
    world_rot = np.empty((n_joints, 3, 3, n_frames))
    top = np.eye(4) if root_matrix is None else np.asarray(root_matrix, dtype=np.float64)
    if joints is not None:
        positions[~joints], world_rot[~joints] = np.nan, np.nan
    for j in range(n_joints) if joints is None else np.flatnonzero(joints):
        p = skeleton.parents[j]
        rest = skeleton.rest_rotations[j]
        parent_rot = top[:3, :3, None] if p < 0 else world_rot[p]
        parent_pos = top[:3, 3, None] if p < 0 else positions[p]
        local = skeleton.offsets[j][:, None]
        if translations is not None:
            local = local + rest @ np.asarray(translations[:, j], dtype=np.float64).T
        positions[j] = parent_pos + matmul_components(parent_rot, local)
        own = np.ascontiguousarray(np.transpose(rotations[:, j], (1, 2, 0)), dtype=np.float64)
        matmul_components(matmul_components(parent_rot, rest[:, :, None]), own, out=world_rot[j])
    return np.transpose(positions, (2, 0, 1)), np.transpose(world_rot, (3, 0, 1, 2))


def motion_positions(motion: Motion) -> npt.NDArray[np.float64]:
    """World joint positions of a take, (frames, joints, 3) in cm."""
    translations, rotations = local_transforms(motion)
    return np.ascontiguousarray(forward_kinematics(motion.skeleton, rotations, translations)[0])


def tail_positions(skeleton: Skeleton, positions: npt.NDArray, world_rotations: npt.NDArray) -> npt.NDArray:
    """World position of each joint's bone tail, (frames, joints, 3)."""
    # Column by column: a stacked matmul broadcasting (joints, 3, 1) runs 3x3 products one by one.
    offsets = skeleton.tail_offsets
    return (
        positions
        + world_rotations[..., 0] * offsets[:, 0, None]
        + world_rotations[..., 1] * offsets[:, 1, None]
        + world_rotations[..., 2] * offsets[:, 2, None]
    )


def rest_positions(skeleton: Skeleton) -> npt.NDArray[np.float64]:
    """Rest-pose world joint positions, (joints, 3)."""
    eye = np.broadcast_to(np.eye(3), (1, skeleton.n_joints, 3, 3))
    return forward_kinematics(skeleton, eye)[0][0]
