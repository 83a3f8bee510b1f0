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
    lengths,
    matmul3,
    matrix_to_euler,
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_between,
    times_fixed,
)
from .skeleton import Motion, Skeleton, forward_kinematics, tail_positions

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
    # joint-major (joints, frames, 3): each joint's frames contiguous; returned as a (frames, ...) view
    source = np.empty((joint_positions.shape[1], joint_positions.shape[0], 3))
    source[...] = np.swapaxes(joint_positions, 0, 1)
    bones = [j for j in range(source.shape[0]) if parents[j] >= 0 and np.isfinite(rest_lengths[j])]
    if sweeps > 0 and bones:
        finite = np.all(np.isfinite(source), axis=-1)  # (joints, frames)
        lost = ~finite
        source[lost] = 0.0  # while relaxing: bones touching a NaN joint are left out (valid = 0)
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
                norm = lengths(step)
                error = (norm - rest_lengths[j]) / np.maximum(norm, 1e-9)  # a joint on its parent: no move
                error[norm <= 1e-9] = 0.0
                child, parent = parts[j]
                source[p] += step * (error * parent)[:, None]
                step *= (error * child)[:, None]
                source[j] -= step
        source[lost] = np.nan
    out = source.copy()
    for j in bones:
        p = parents[j]
        direction = source[j] - out[p]
        norm = lengths(direction)[..., None]
        usable = norm > 1e-9  # False for NaN and for a joint sitting on its parent
        unit = direction / np.where(usable, norm, 1.0)
        out[j] = np.where(usable, out[p] + unit * rest_lengths[j], source[j])
    return np.swapaxes(out, 0, 1)


def place_unseen_knees(joint_positions: npt.NDArray, lengths: npt.NDArray) -> npt.NDArray[np.float64]:
    """The positions with each knee seen in no frame (NaN throughout) put, where its hip and ankle
    are known, where a thigh and shin of ``lengths`` (per joint, to its parent) place it, bent the
    way the body faces (:func:`body_facing`), as the kinematic fill bends a knee it never saw;
    frames where the leg points the way the body faces (FACING_LEAST_SINE), or the hips are
    unknown, stay NaN. A knee seen in some frame is left as it is (a gap in it is the fill's). A
    leg stretched beyond its two bones keeps the knee on the straight line. Vectorised over frames."""
    out = np.array(joint_positions, dtype=np.float64)
    finite = np.all(np.isfinite(out), axis=-1)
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
    lost = np.asarray(lost, dtype=bool) | ~np.all(np.isfinite(out), axis=-1)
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
    orig_tails = tail_positions(skeleton, orig_pos, orig_rot)

    head_target_of, tail_target_of = _targets_by_bone(joint_map)
    controlled = _controlled_targets(skeleton, head_target_of)

    # Joint-major working arrays (joints, frames, ...): every per-joint slice below is contiguous.
    # The results are returned as (frames, joints, ...) views of them.
    local_rot = np.empty((n_joints, n_frames, 3, 3))
    local_rot[...] = np.swapaxes(rotations, 0, 1)
    local_pos = np.empty((n_joints, n_frames, 3))
    local_pos[...] = np.swapaxes(translations, 0, 1)
    goals = np.ascontiguousarray(np.swapaxes(targets, 0, 1))  # (model joints, frames, 3)
    new_rot = local_rot  # a joint's solved rotation replaces its original once that has been used
    world_rot = np.empty((n_joints, n_frames, 3, 3))
    world_pos = np.empty((n_joints, n_frames, 3))
    hips = int(joint_map.bone_index[ROOT_JOINT]) if not joint_map.use_tail[ROOT_JOINT] else -1
    world_rot[~used], world_pos[~used] = np.nan, np.nan
    for j in np.flatnonzero(used):  # the others keep their local transforms and place no model joint
        p = skeleton.parents[j]
        if p < 0:
            parent_rot = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
            parent_pos = np.zeros((n_frames, 3))
        else:
            parent_rot, parent_pos = world_rot[p], world_pos[p]
        # The hips' bone moves onto its target (under a root bone above the hips too), as does a root
        # with a joint on its head; its translation is in its parent's space, along its rest axes.
        moves = j == hips or (p < 0 and j in head_target_of)
        if moves and j in head_target_of and (free_joints is None or j in free_joints):
            target = goals[ROOT_JOINT] if j == hips else goals[head_target_of[j][0]]
            wanted = np.einsum("fji,fj->fi", parent_rot, target - parent_pos) - skeleton.offsets[j]
            solved = wanted @ skeleton.rest_rotations[j]
            local_pos[j] = np.where(np.isfinite(solved), solved, local_pos[j])
        base_rot = times_fixed(parent_rot, skeleton.rest_rotations[j])
        local_offset = skeleton.offsets[j] + local_pos[j] @ skeleton.rest_rotations[j].T
        world_pos[j] = parent_pos + np.einsum("fij,fj->fi", parent_rot, local_offset)
        start = matmul3(base_rot, local_rot[j], out=world_rot[j])
        if j not in head_target_of and j not in tail_target_of:
            continue  # an unmapped bone (a root above the hips too) keeps its original local rotation
        if free_joints is not None and j not in free_joints:
            continue  # a bone left out keeps its original local rotation; those below solve under it

        own, goal = _aimed_points(
            j, (orig_pos, orig_rot, orig_tails), goals, head_target_of, tail_target_of, controlled
        )
        if not own:
            continue
        current = np.transpose(matmul3(start, np.stack(own, axis=-1)), (2, 0, 1))  # (targets, frames, 3)
        wanted = np.stack(goal) - world_pos[j][None]
        world_rot[j] = matmul3(_aim(current, wanted), start)
        matmul3(np.swapaxes(base_rot, -1, -2), world_rot[j], out=new_rot[j])
    new_rot, local_pos = np.swapaxes(new_rot, 0, 1), np.swapaxes(local_pos, 0, 1)
    if return_pose:
        return new_rot, local_pos, np.swapaxes(world_pos, 0, 1), np.swapaxes(world_rot, 0, 1)
    return new_rot, local_pos


def _targets_by_bone(joint_map: ResolvedJointMap) -> tuple[dict[int, list[int]], dict[int, list[int]]]:
    """Per skeleton bone, the model joints on its head and on its tail."""
    head_target_of: dict[int, list[int]] = {}
    tail_target_of: dict[int, list[int]] = {}
    for m, bone in enumerate(joint_map.bone_index):
        if bone >= 0:
            (tail_target_of if joint_map.use_tail[m] else head_target_of).setdefault(int(bone), []).append(m)
    return head_target_of, tail_target_of


def _aimed_points(j, original, goals, head_target_of, tail_target_of, controlled) -> tuple[list, list]:
    """Vectors in joint ``j``'s own frame to the points it aims (from the original pose), and their goals."""
    orig_pos, orig_rot, orig_tails = original
    inv_orig = np.swapaxes(orig_rot[:, j], -1, -2)
    own, goal = [], []
    for m in tail_target_of.get(j, []):
        own.append(np.einsum("fij,fj->fi", inv_orig, orig_tails[:, j] - orig_pos[:, j]))
        goal.append(goals[m])
    for k in controlled[j]:
        for m in head_target_of[k]:
            own.append(np.einsum("fij,fj->fi", inv_orig, orig_pos[:, k] - orig_pos[:, j]))
            goal.append(goals[m])
    return own, goal


#: Below this ratio of the second to the first singular value, the targets are (nearly) on one line
#: and cannot fix the twist: the joint is only swung, keeping its twist.
WELL_POSED = 0.02


def _aim(current: npt.NDArray, wanted: npt.NDArray) -> npt.NDArray:
    """(targets, frames, 3) vectors now and wanted -> (frames, 3, 3) rotation taking one to the other.

    Two or more targets that span a plane: the least-squares rotation (Kabsch, with a batched SVD).
    One target, or targets on one line: the smallest rotation aiming their sum, so the joint keeps
    its twist. Targets that are NaN in a frame are ignored there; with none valid, identity.
    """
    valid = np.all(np.isfinite(wanted), axis=-1) & (lengths(current) > 1e-9)
    have = np.where(valid[..., None], current, 0.0)
    want = np.where(valid[..., None], wanted, 0.0)
    swing = rotation_between(have.sum(axis=0), want.sum(axis=0))  # identity where nothing is valid
    if current.shape[0] == 1:
        return swing
    covariance = matmul3(np.transpose(have, (1, 2, 0)), np.transpose(want, (1, 0, 2)))  # (frames, 3, 3)
    u, singular, vt = np.linalg.svd(covariance)
    v = np.swapaxes(vt, -1, -2)
    flip = np.sign(np.linalg.det(matmul3(v, np.swapaxes(u, -1, -2))))
    correction = np.ones((len(flip), 3))
    correction[:, 2] = np.where(flip == 0, 1.0, flip)
    best = matmul3(v * correction[:, None, :], np.swapaxes(u, -1, -2))
    spread = singular[:, 1] > WELL_POSED * np.maximum(singular[:, 0], 1e-12)
    return np.where(spread[:, None, None], best, swing)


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
