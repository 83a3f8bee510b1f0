"""Geometry the add-on needs, vectorised over frames (pure numpy).

* :func:`project_bone_lengths` puts each joint back at its rest distance from its parent.
* :func:`place_lost_knees` puts a knee lost between frames where it was seen where its thigh and
  shin place it, turned about the hip-ankle line as in those frames (:func:`hip_ankle_frame`,
  from :func:`body_facing`; the offline kinematic fill measures its turn the same way).
* :func:`solve_pose` turns cleaned joint positions back into bone rotations and a root location,
  starting from the original pose so that what positions cannot say (a bone's twist about its
  own axis, bones that no model joint pins down) stays as it was.
* :func:`rotations_to_mode` writes local rotations as quaternions or any Euler order, continuous
  with the original curves.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .contacts import FOOT_POINTS, UP
from .feet import two_bone_ik
from .jointset import LIMBS, MODEL_JOINTS, MODEL_PARENTS, ROOT_JOINT, ResolvedJointMap
from .rotations import (
    euler_to_matrix,
    finite_points,
    lengths,
    matmul_components,
    matrix_to_euler,
    matrix_to_quaternion,
    quaternion_to_matrix,
    quaternion_to_matrix_components,
    rotation_between_components,
)
from .skeleton import Motion, Skeleton, forward_kinematics

#: Sweeps of the relaxation that :func:`project_bone_lengths` runs before its exact pass: where more
#: gain little on the validation takes, for a few ms each (docs/RESULTS.md, "Bone lengths").
RELAX_SWEEPS = 5
#: How far a seen joint moves, against a missing one (1): almost not at all.
SEEN_SHARE = 1e-3
#: (hip, knee, ankle) of each leg, for :func:`place_lost_knees`. Only legs: an arm's turn about its
#: shoulder-wrist line, carried across a gap, is further off than the model's guess of it
#: (docs/RESULTS.md, "Lost knees").
KNEE_CHAINS = tuple(
    (MODEL_JOINTS.index(top), MODEL_JOINTS.index(middle), MODEL_JOINTS.index(below[0]))
    for top, middle, below in LIMBS
    if top.endswith("Thigh")
)
#: The way the body faces, off the hip-ankle line, gives the turn about it its zero; a leg pointing
#: within this (sine) of it gives none, and its knee is left as it is.
FACING_LEAST_SINE = 0.2
#: A seen knee gives its turn only where it is bent: its thigh at least this (sine) off the hip-ankle
#: line (a straight leg's turn is its jitter's) ...
KNEE_LEAST_BEND = 0.1
#: ... and a lost one takes it at most this long (seconds) from the nearest frame that gave it: as
#: far as it was measured (the middle of a 60-frame gap at 24 fps; further, the model's guess).
KNEE_TURN_HELD_S = 2.5


def project_bone_lengths(
    joint_positions: npt.NDArray,  # (frames, joints, 3)
    rest_lengths: npt.NDArray,  # (joints,) distance to the parent, cm
    parents: npt.NDArray[np.int64] = MODEL_PARENTS,
    free: npt.NDArray[np.bool_] | None = None,  # (frames, joints) joints that were missing: guessed
    sweeps: int = RELAX_SWEEPS,
) -> npt.NDArray[np.float64]:
    """Joints at their rest distances from their parents, moved as little as the guesses allow.

    First ``sweeps`` sweeps of relaxation over the bones: each bone's length error is taken out by
    moving both its ends along it, shared by how free each end is. A joint in ``free`` (missing, so
    the model guessed it) takes nearly all of it from a seen neighbour, and two seen joints (the
    root too) share it equally. Then the exact pass: each child onto the sphere of its rest
    length around its (already moved) parent, in hierarchy order. So a lost knee is put where it
    fits between the seen hip and ankle, instead of the seen ankle being dragged after the guessed
    knee, which the exact pass alone does. ``sweeps=0`` is the exact pass alone. A joint sitting
    exactly on its parent, or missing (NaN), stays where it is and moves no neighbour."""
    # component-major (joints, 3, frames): each bone's products run over whole rows of frames; a copy
    # always (it is relaxed in place), even where the transposed input is already contiguous
    source = np.array(np.transpose(joint_positions, (1, 2, 0)), dtype=np.float64, order="C")
    bones = [j for j in range(source.shape[0]) if parents[j] >= 0 and np.isfinite(rest_lengths[j])]
    if sweeps > 0 and bones:
        finite = np.isfinite(source[:, 0]) & np.isfinite(source[:, 1]) & np.isfinite(source[:, 2])  # (joints, frames)
        lost = ~finite
        np.copyto(source, 0.0, where=lost[:, None])  # while relaxing: bones touching a NaN joint are left out
        share = np.full(finite.shape, SEEN_SHARE)
        if free is not None:
            share[np.swapaxes(np.asarray(free, dtype=bool), 0, 1)] = 1.0
        parts = {}  # per bone: (how much of the error the child takes, the parent's), 0 where invalid
        for j in bones:
            p = parents[j]
            valid = finite[j] & finite[p]
            child = np.where(valid, share[j] / (share[j] + share[p]), 0.0)
            parts[j] = (child, np.where(valid, 1.0 - child, 0.0))
        step = np.empty(source.shape[1:])
        for _ in range(sweeps):
            for j in bones:  # loops over bones, vectorised over frames
                p = parents[j]
                np.subtract(source[j], source[p], out=step)
                norm = np.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
                error = (norm - rest_lengths[j]) / np.maximum(norm, 1e-9)  # a joint on its parent: no move
                error[norm <= 1e-9] = 0.0
                child, parent = parts[j]
                source[p] += step * (error * parent)
                step *= error * child
                source[j] -= step
        np.copyto(source, np.nan, where=lost[:, None])
    out = source.copy()
    for j in bones:
        p = parents[j]
        direction = source[j] - out[p]
        norm = np.sqrt(direction[0] * direction[0] + direction[1] * direction[1] + direction[2] * direction[2])
        usable = norm > 1e-9  # False for NaN and for a joint sitting on its parent
        unit = direction / np.where(usable, norm, 1.0)
        out[j] = np.where(usable, out[p] + unit * rest_lengths[j], source[j])
    return np.ascontiguousarray(np.transpose(out, (2, 0, 1)))


def place_unseen_knees(joint_positions: npt.NDArray, lengths: npt.NDArray) -> npt.NDArray[np.float64]:
    """The positions with each knee seen in no frame (NaN throughout) put, where its hip and ankle
    are known, where a thigh and shin of ``lengths`` (per joint, to its parent) place it, bent the
    way the body faces (:func:`body_facing`), as the kinematic fill bends a knee it never saw;
    frames where the leg points the way the body faces (FACING_LEAST_SINE), or the hips are
    unknown, stay NaN. A knee seen in some frame is left as it is (a gap in it is the fill's). A
    leg stretched beyond its two bones keeps the knee on the straight line. Vectorised over frames."""
    out = np.array(joint_positions, dtype=np.float64)
    finite = finite_points(out)
    facing = None
    for hip, knee, ankle in KNEE_CHAINS:
        if finite[:, knee].any():
            continue
        gone = finite[:, hip] & finite[:, ankle]
        thigh, shin = float(lengths[knee]), float(lengths[ankle])
        if not gone.any() or not (thigh > 0 and shin > 0):
            continue
        if facing is None:
            facing = body_facing(out)
        reach, forward, _, size = hip_ankle_frame(out, hip, ankle, facing)
        frames = np.flatnonzero(gone & (size >= FACING_LEAST_SINE))
        if not len(frames):
            continue
        top, bottom, bend = out[frames, hip], out[frames, ankle], forward[frames]
        ones = np.ones(len(frames))
        out[frames, knee] = two_bone_ik(top, top + bend, bottom, thigh * ones, shin * ones, bend)[0]
    return out


def place_lost_knees(
    joint_positions: npt.NDArray,  # (frames, joints, 3) cleaned, Y up
    lost: npt.NDArray[np.bool_],  # (frames, joints) the joints that were missing (guessed)
    rest_lengths: npt.NDArray,  # (joints,) distance to the parent
    fps: float = 120.0,
) -> npt.NDArray[np.float64]:
    """The positions with each knee that was lost while its hip and ankle were seen put where its
    thigh and shin of ``rest_lengths`` place it, turned about the hip-ankle line by the angle of the
    frames where it was seen bent (KNEE_LEAST_BEND), carried across the gap on the straight line
    (held past the take's first and last such frame), up to KNEE_TURN_HELD_S from the nearest. The
    angle is measured from the way the body faces. A knee seen in no frame stays where it is: the
    way the body faces alone puts it further off than the model's guess (docs/RESULTS.md, "Lost
    knees"); so does one whose hip and ankle are further apart than the two bones reach (not after
    rest lengths). Vectorised over frames."""
    out = np.array(joint_positions, dtype=np.float64)
    lost = np.asarray(lost, dtype=bool) | ~finite_points(out)
    facing = None
    for hip, knee, ankle in KNEE_CHAINS:
        gone = lost[:, knee] & ~lost[:, hip] & ~lost[:, ankle]
        thigh, shin = float(rest_lengths[knee]), float(rest_lengths[ankle])
        if not gone.any() or lost[:, knee].all() or not (thigh > 0 and shin > 0):
            continue
        if facing is None:
            facing = body_facing(out)
        reach, forward, side, size = hip_ankle_frame(out, hip, ankle, facing)
        offset = np.nan_to_num(out[:, knee] - out[:, hip])
        across, ahead = np.sum(offset * side, axis=-1), np.sum(offset * forward, axis=-1)
        bent = np.hypot(across, ahead) >= KNEE_LEAST_BEND * thigh
        sampled = np.flatnonzero(~lost[:, knee] & ~lost[:, hip] & ~lost[:, ankle] & (size >= FACING_LEAST_SINE) & bent)
        if not len(sampled):
            continue
        placeable = np.flatnonzero(gone & (size >= FACING_LEAST_SINE) & (reach <= (thigh + shin) * (1 + 1e-9)))
        after = np.minimum(np.searchsorted(sampled, placeable), len(sampled) - 1)  # the nearest sampled either side
        apart = np.minimum(np.abs(placeable - sampled[np.maximum(after - 1, 0)]), np.abs(sampled[after] - placeable))
        placeable = placeable[apart <= KNEE_TURN_HELD_S * fps]
        if not len(placeable):
            continue
        swivel = np.interp(placeable, sampled, np.unwrap(np.arctan2(across, ahead)[sampled]))[:, None]
        bend = np.cos(swivel) * forward[placeable] + np.sin(swivel) * side[placeable]
        top, bottom = out[placeable, hip], out[placeable, ankle]
        ones = np.ones(len(placeable))
        out[placeable, knee] = two_bone_ik(top, top + bend, bottom, thigh * ones, shin * ones, bend)[0]
    return out


def hip_ankle_frame(
    joint_positions: npt.NDArray, hip: int, ankle: int, facing: npt.NDArray
) -> tuple[npt.NDArray, npt.NDArray, npt.NDArray, npt.NDArray]:
    """Per frame, the axes a knee turns in about its hip-ankle line: (frames,) the hip-ankle distance,
    (frames, 3) ``facing`` taken off the line and the side across both (of length 1), and (frames,)
    how far ``facing`` is off the line (a sine: 0 where the leg points the way the body faces)."""
    axis = joint_positions[:, ankle] - joint_positions[:, hip]
    reach = lengths(axis)
    axis = axis / np.maximum(reach, 1e-9)[:, None]
    forward = facing - np.sum(facing * axis, axis=-1, keepdims=True) * axis
    size = lengths(forward)
    forward /= np.maximum(size, 1e-9)[:, None]
    return reach, forward, np.cross(axis, forward), size


def body_facing(joint_positions: npt.NDArray) -> npt.NDArray[np.float64]:
    """(frames, 3) the way the body faces, of length 1: level, across the hips, on the side the toes point to."""
    left, right = MODEL_JOINTS.index("lThigh"), MODEL_JOINTS.index("rThigh")
    across = joint_positions[:, left] - joint_positions[:, right]
    up = np.zeros(3)
    up[UP] = 1.0
    facing = np.cross(across, up)
    facing /= np.maximum(lengths(facing), 1e-9)[:, None]
    toes = sum(joint_positions[:, toe] - joint_positions[:, ankle] for ankle, toe in FOOT_POINTS.values())
    return -facing if np.nansum(facing * toes) < 0 else facing


def _controlled_targets(skeleton: Skeleton, head_target_of: dict[int, list[int]]) -> dict[int, list[int]]:
    """For each joint, the joints whose head targets its rotation aims: the nearest targeted joints below it."""
    children: dict[int, list[int]] = {}
    for j, p in enumerate(skeleton.parents):
        children.setdefault(int(p), []).append(j)
    controlled: dict[int, list[int]] = {}
    for j in range(skeleton.n_joints):
        found, stack = [], list(children.get(j, []))
        while stack:
            k = stack.pop()
            if k in head_target_of:
                found.append(k)
            else:
                stack.extend(children.get(k, []))
        controlled[j] = sorted(found)
    return controlled


def solve_pose(
    skeleton: Skeleton,
    rotations: npt.NDArray,  # (frames, joints, 3, 3) original local rotations
    translations: npt.NDArray,  # (frames, joints, 3) original local translations
    target_positions: npt.NDArray,  # (frames, model joints, 3) cleaned positions, NaN = leave free
    joint_map: ResolvedJointMap,
    root_matrix: npt.NDArray | None = None,  # (4, 4) object matrix the positions are given in
    return_pose: bool = False,
    original_pose: tuple[npt.NDArray, npt.NDArray] | None = None,  # forward_kinematics of the input, if known
    free_joints: set[int] | None = None,  # only these joints may change (None: all); the rest keep their pose
):
    """Local rotations and translations that put the mapped bone points on ``target_positions``
    (with ``return_pose``, also the solved pose's joint positions and world rotations, armature space).

    Each joint whose head is mapped (and the root) is turned, in hierarchy order, so that the
    vectors to the next mapped points below it (its own mapped tail, and the heads of the nearest
    mapped descendants, reached through unmapped bones at their original local rotation) point at
    their targets: the least-squares rotation when they span a plane, else the smallest rotation
    that aims them, which keeps the original twist. The translation of the hips' bone (below a root
    bone above the hips too) puts it on its target (frames where that target is NaN keep the
    original translation). Joints not mapped keep their original local transforms; the pose
    returned is NaN for the bones with no mapped bone at or below them (they place no model joint).

    One loop over the bones in hierarchy order, kept whole: each bone's solve needs its parent's.
    """
    n_frames, n_joints = rotations.shape[:2]
    targets = np.asarray(target_positions, dtype=np.float64)
    if root_matrix is not None:  # work in armature space: scale, rotation and offset of the object undone
        inverse = np.linalg.inv(np.asarray(root_matrix, dtype=np.float64))
        targets = targets @ inverse[:3, :3].T + inverse[:3, 3]

    used = joint_map.bones_used(skeleton.parents)
    orig_pos, orig_rot = original_pose or forward_kinematics(skeleton, rotations, translations, joints=used)
    # component-major (joints, 3, frames) and (joints, 3, 3, frames): forward_kinematics's own arrays
    original = (np.transpose(orig_pos, (1, 2, 0)), np.transpose(orig_rot, (1, 2, 3, 0)), skeleton.tail_offsets)

    head_target_of, tail_target_of = _targets_by_bone(joint_map)
    controlled = _controlled_targets(skeleton, head_target_of)

    # Component-major working arrays: a bone's rotations are (3, 3, frames) and its points (3,
    # frames), each component's frames side by side, so that every product below is a few long
    # elementwise loops (rotations.matmul_components). The bones solved are written back at the end.
    new_rot = np.array(rotations, dtype=np.float64)  # the bones not solved keep their local transforms
    new_pos = np.array(translations, dtype=np.float64)
    goals = np.ascontiguousarray(np.transpose(targets, (1, 2, 0)))  # (model joints, 3, frames)
    world_rot = np.empty((n_joints, 3, 3, n_frames))
    world_pos = np.empty((n_joints, 3, n_frames))
    hips = int(joint_map.bone_index[ROOT_JOINT]) if not joint_map.use_tail[ROOT_JOINT] else -1
    world_rot[~used], world_pos[~used] = np.nan, np.nan
    for j in np.flatnonzero(used):  # the others keep their local transforms and place no model joint
        p = skeleton.parents[j]
        rest = skeleton.rest_rotations[j]
        # the root's parent is the armature: the identity, at the origin
        parent_rot = np.eye(3)[:, :, None] if p < 0 else world_rot[p]
        parent_pos = np.zeros((3, 1)) if p < 0 else world_pos[p]
        local_pos = np.ascontiguousarray(new_pos[:, j].T)  # (3, frames)
        # The hips' bone moves onto its target (under a root bone above the hips too), as does a root
        # with a joint on its head; its translation is in its parent's space, along its rest axes.
        moves = j == hips or (p < 0 and j in head_target_of)
        if moves and j in head_target_of and (free_joints is None or j in free_joints):
            target = goals[ROOT_JOINT] if j == hips else goals[head_target_of[j][0]]
            wanted = matmul_components(np.swapaxes(parent_rot, 0, 1), target - parent_pos)
            solved = rest.T @ (wanted - skeleton.offsets[j][:, None])
            local_pos = np.where(np.isfinite(solved), solved, local_pos)
            new_pos[:, j] = local_pos.T
        base_rot = matmul_components(parent_rot, rest[:, :, None])
        world_pos[j] = parent_pos + matmul_components(parent_rot, skeleton.offsets[j][:, None] + rest @ local_pos)
        local_rot = np.ascontiguousarray(np.transpose(new_rot[:, j], (1, 2, 0)))
        start = matmul_components(base_rot, local_rot, out=world_rot[j])
        if j not in head_target_of and j not in tail_target_of:
            continue  # an unmapped bone (a root above the hips too) keeps its original local rotation
        if free_joints is not None and j not in free_joints:
            continue  # a bone left out keeps its original local rotation; those below solve under it

        own, goal = _aimed_points(j, original, goals, head_target_of, tail_target_of, controlled)
        if not own:
            continue
        current = matmul_components(start, np.stack(own, axis=1))  # (3, targets, frames)
        wanted = np.stack(goal) - world_pos[j][None]  # (targets, 3, frames)
        world_rot[j] = matmul_components(_aim(np.swapaxes(current, 0, 1), wanted), start)
        new_rot[:, j] = np.transpose(matmul_components(np.swapaxes(base_rot, 0, 1), world_rot[j]), (2, 0, 1))
    if return_pose:
        return new_rot, new_pos, np.transpose(world_pos, (2, 0, 1)), np.transpose(world_rot, (3, 0, 1, 2))
    return new_rot, new_pos


def _targets_by_bone(joint_map: ResolvedJointMap) -> tuple[dict[int, list[int]], dict[int, list[int]]]:
    """Per skeleton bone, the model joints on its head and on its tail."""
    head_target_of: dict[int, list[int]] = {}
    tail_target_of: dict[int, list[int]] = {}
    for m, bone in enumerate(joint_map.bone_index):
        if bone >= 0:
            (tail_target_of if joint_map.use_tail[m] else head_target_of).setdefault(int(bone), []).append(m)
    return head_target_of, tail_target_of


def _aimed_points(j, original, goals, head_target_of, tail_target_of, controlled) -> tuple[list, list]:
    """Vectors (3, frames) in joint ``j``'s own frame to the points it aims (from the original
    pose, component-major), and their goals."""
    orig_pos, orig_rot, tail_offsets = original
    inverse = np.swapaxes(orig_rot[j], 0, 1)
    own, goal = [], []
    for m in tail_target_of.get(j, []):  # the bone's own tail: its offset, in its own frame
        own.append(np.broadcast_to(tail_offsets[j][:, None], orig_pos[j].shape))
        goal.append(goals[m])
    for k in controlled[j]:
        for m in head_target_of[k]:
            own.append(matmul_components(inverse, orig_pos[k] - orig_pos[j]))
            goal.append(goals[m])
    return own, goal


#: Below this ratio of the second to the first singular value, the targets are (nearly) on one line
#: and cannot fix the twist: the joint is only swung, keeping its twist.
WELL_POSED = 0.02


def _aim(current: npt.NDArray, wanted: npt.NDArray) -> npt.NDArray:
    """(targets, 3, frames) vectors now and wanted -> (3, 3, frames) rotation taking one to the other.

    Two or more targets that span a plane: the least-squares rotation (:func:`least_squares_rotation`).
    One target, or targets on one line: the smallest rotation aiming their sum, so the joint keeps
    its twist. Targets that are NaN in a frame are ignored there; with none valid, identity.
    """
    squared = current[:, 0] * current[:, 0] + current[:, 1] * current[:, 1] + current[:, 2] * current[:, 2]
    finite = np.isfinite(wanted[:, 0]) & np.isfinite(wanted[:, 1]) & np.isfinite(wanted[:, 2])
    valid = finite & (np.sqrt(squared) > 1e-9)  # (targets, frames)
    have = np.where(valid[:, None], current, 0.0)
    want = np.where(valid[:, None], wanted, 0.0)
    swing = rotation_between_components(have.sum(axis=0), want.sum(axis=0))  # identity where nothing is valid
    if current.shape[0] == 1:
        return swing
    best, spread = least_squares_rotation(have, want)
    return np.where(spread, best, swing)


def least_squares_rotation(have: npt.NDArray, want: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray[np.bool_]]:
    """(targets, 3, frames) vectors -> the rotation (3, 3, frames) that takes ``have`` nearest to
    ``want`` in least squares, and (frames,) where it is well posed: the vectors span a plane (the
    second singular value of their covariance at least WELL_POSED of the first).

    Horn's quaternion method, for every frame at once: the rotation is the eigenvector of the 4x4
    key matrix with the largest eigenvalue, found by Newton's method on its characteristic
    polynomial (from above, where it falls monotonically to that root) and read off the adjugate of
    the key matrix less that eigenvalue. The same rotation as Kabsch's SVD (reflections excluded),
    without numpy's batched SVD, which calls LAPACK once per 3x3 matrix."""
    c = sum(h[:, None] * w[None] for h, w in zip(have, want, strict=True))  # (3, 3, frames)
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = c
    key = np.array([
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, syy - sxx - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, szz - sxx - syy],
    ])  # fmt: skip
    c2 = -2.0 * np.sum(c * c, axis=(0, 1))
    c1 = -8.0 * _det3(c)
    c0 = _adjugate4(key)[1]
    top = 0.5 * np.sum(have * have + want * want, axis=(0, 1))  # at least the largest eigenvalue
    for _ in range(NEWTON_STEPS):
        value = ((top * top + c2) * top + c1) * top + c0
        slope = (4.0 * top * top + 2.0 * c2) * top + c1
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.where(slope > 0, value / slope, 0.0)
        top -= step
        if np.all(np.abs(step) <= 1e-14 * np.abs(top)):
            break
    shifted = key - top * np.eye(4)[:, :, None]
    adjugate = _adjugate4(shifted)[0]  # each column along the eigenvector (the eigenvalue once)
    column = np.argmax(np.abs(np.stack([adjugate[i, i] for i in range(4)])), axis=0)
    q = np.take_along_axis(adjugate, column[None, None], axis=1)[:, 0]  # (4, frames)
    rotation = quaternion_to_matrix_components(*np.where(np.all(q == 0, axis=0), np.eye(4)[:, :1], q))
    second, first = _top_singular_values(c)
    return rotation, second > WELL_POSED * np.maximum(first, 1e-12)


#: Most Newton steps for the key matrix's largest eigenvalue; they stop sooner once it is exact.
NEWTON_STEPS = 60


def _det3(m: npt.NDArray) -> npt.NDArray:
    """(3, 3, frames) -> (frames,) determinants."""
    return (
        m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
        - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
        + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
    )


def _adjugate4(a: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
    """(4, 4, frames) -> the adjugates (4, 4, frames) and determinants (frames,), from 2x2 minors."""
    (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = a
    s0, s1, s2 = a00 * a11 - a10 * a01, a00 * a12 - a10 * a02, a00 * a13 - a10 * a03
    s3, s4, s5 = a01 * a12 - a11 * a02, a01 * a13 - a11 * a03, a02 * a13 - a12 * a03
    c5, c4, c3 = a22 * a33 - a32 * a23, a21 * a33 - a31 * a23, a21 * a32 - a31 * a22
    c2, c1, c0 = a20 * a33 - a30 * a23, a20 * a32 - a30 * a22, a20 * a31 - a30 * a21
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    adjugate = np.array([
        [a11 * c5 - a12 * c4 + a13 * c3, a02 * c4 - a01 * c5 - a03 * c3,
         a31 * s5 - a32 * s4 + a33 * s3, a22 * s4 - a21 * s5 - a23 * s3],
        [a12 * c2 - a10 * c5 - a13 * c1, a00 * c5 - a02 * c2 + a03 * c1,
         a32 * s2 - a30 * s5 - a33 * s1, a20 * s5 - a22 * s2 + a23 * s1],
        [a10 * c4 - a11 * c2 + a13 * c0, a01 * c2 - a00 * c4 - a03 * c0,
         a30 * s4 - a31 * s2 + a33 * s0, a21 * s2 - a20 * s4 - a23 * s0],
        [a11 * c1 - a10 * c3 - a12 * c0, a00 * c3 - a01 * c1 + a02 * c0,
         a31 * s1 - a30 * s3 - a32 * s0, a20 * s3 - a21 * s1 + a22 * s0],
    ])  # fmt: skip
    return adjugate, det


def _top_singular_values(c: npt.NDArray) -> tuple[npt.NDArray, npt.NDArray]:
    """(3, 3, frames) -> the second and the largest singular value (frames,): the eigenvalues of
    c^T c in closed form (the trigonometric solution of the symmetric 3x3 case)."""
    m = np.einsum("kin,kjn->ijn", c, c)  # c^T c
    off = m[0, 1] ** 2 + m[0, 2] ** 2 + m[1, 2] ** 2
    mean = (m[0, 0] + m[1, 1] + m[2, 2]) / 3.0
    spread = np.sqrt(((m[0, 0] - mean) ** 2 + (m[1, 1] - mean) ** 2 + (m[2, 2] - mean) ** 2 + 2.0 * off) / 6.0)
    safe = np.where(spread > 0, spread, 1.0)
    b = (m - mean * np.eye(3)[:, :, None]) / safe
    angle = np.arccos(np.clip(_det3(b) / 2.0, -1.0, 1.0)) / 3.0
    largest = mean + 2.0 * spread * np.cos(angle)
    smallest = mean + 2.0 * spread * np.cos(angle + 2.0 * np.pi / 3.0)
    middle = 3.0 * mean - largest - smallest
    return np.sqrt(np.maximum(middle, 0.0)), np.sqrt(np.maximum(largest, 0.0))


def rotations_to_mode(
    rotations: npt.NDArray,  # (frames, 3, 3) local rotations of one bone
    mode: str,  # "QUATERNION", "AXIS_ANGLE" (angle, x, y, z) or a Blender Euler order such as "XYZ"
    reference: npt.NDArray | None = None,  # original values in that mode: (frames, 4) or (frames, 3)
) -> npt.NDArray[np.float64]:
    """Local rotations in a bone's rotation mode, continuous with ``reference`` (no flips)."""
    if mode == "QUATERNION":
        return matrix_to_quaternion(rotations, reference)
    if mode == "AXIS_ANGLE":
        ref_q = None if reference is None else _axis_angle_to_quaternion(reference)
        q = matrix_to_quaternion(rotations, ref_q)
        half = np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), q[..., 0])
        sin_half = np.sin(half)[..., None]
        axis = np.where(sin_half > 1e-12, q[..., 1:] / np.where(sin_half > 1e-12, sin_half, 1.0), [0.0, 1.0, 0.0])
        angle = 2.0 * half[..., None]
        if reference is not None:
            ref_axis = np.asarray(reference, dtype=np.float64)[..., 1:]
            axis = np.where(sin_half > 1e-12, axis, ref_axis)  # keep the original axis where there is no rotation
            # (angle, axis) and (-angle, -axis) are the same rotation: keep the axis on the original's side
            flip = np.sum(axis * ref_axis, axis=-1, keepdims=True) < 0
            angle, axis = np.where(flip, -angle, angle), np.where(flip, -axis, axis)
        return np.concatenate([angle, axis], axis=-1)
    return matrix_to_euler(rotations, mode, reference)


def _axis_angle_to_quaternion(values: npt.NDArray) -> npt.NDArray[np.float64]:
    values = np.asarray(values, dtype=np.float64)
    axis = values[..., 1:]
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = np.where(norm > 1e-12, axis / np.where(norm > 1e-12, norm, 1.0), [0.0, 1.0, 0.0])
    half = 0.5 * values[..., 0]
    return np.concatenate([np.cos(half)[..., None], axis * np.sin(half)[..., None]], axis=-1)


def mode_to_rotations(values: npt.NDArray, mode: str) -> npt.NDArray[np.float64]:
    """Inverse of :func:`rotations_to_mode`."""
    if mode == "QUATERNION":
        return quaternion_to_matrix(values)
    if mode == "AXIS_ANGLE":
        return quaternion_to_matrix(_axis_angle_to_quaternion(values))
    return euler_to_matrix(values, mode)


def motion_from_pose(template: Motion, rotations: npt.NDArray, translations: npt.NDArray) -> Motion:
    """A BVH/AMC take with ``template``'s skeleton and channels set from local rotations and
    translations (as :func:`solve_pose` returns them), angles continuous with the template's."""
    skel = template.skeleton
    channels = template.channels.copy()
    for j in range(skel.n_joints):
        cols = skel.rotation_channels[j]
        if (cols >= 0).any():
            reference = np.unwrap(np.deg2rad(template.channels[:, cols]), axis=0)
            angles = rotations_to_mode(rotations[:, j], skel.rotation_orders[j], reference)
            channels[:, cols[cols >= 0]] = np.rad2deg(angles[:, cols >= 0])
        pos = skel.position_channels[j]
        if (pos >= 0).any():  # position channels replace the offset
            channels[:, pos[pos >= 0]] = ((translations[:, j] + skel.offsets[j]) / skel.position_scale)[:, pos >= 0]
    return Motion(skel, channels, template.frame_time_s, template.source)
