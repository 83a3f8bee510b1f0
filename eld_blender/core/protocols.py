"""The corruption protocols the evaluation scores and the tests rebuild (pure numpy).

``model_export/evaluate.py`` runs every protocol over the test takes; the Blender and core tiers
build the same cases (the rigged one: corruption baked into a rig's bone rotations) from here,
without the offline package. ``addon_missing`` and ``addon_denoise`` are the add-on's own path
between its reader and its solve, for a denoiser handed in.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bvh import read_bvh
from .cleanup import detect_faults
from .cmu import CMU_LEAD_IN_FRAMES
from .corruption import (
    add_jitter_cm,
    add_jitter_snr,
    add_joint_jumps,
    add_limb_flips,
    add_limb_swaps,
    add_spikes,
    gap_mask,
    random_occlusion_mask,
)
from .geometry import motion_from_pose, solve_pose
from .jointset import (
    CMU_BVH_JOINT_MAP,
    LEFT_KNEE,
    motion_model_positions,
    rest_model_positions,
    skeleton_model_positions,
)
from .normalize import rest_bone_lengths
from .rates import resample
from .skeleton import Motion, local_transforms


@dataclass(frozen=True)
class Protocol:
    name: str
    kind: str  # snr | gap | jitter_cm | spikes | occlusion | one of FAULTS
    snr_db: float | None = None
    gap_frames: int | None = None
    sigma_cm: float | None = None


PROTOCOLS = [
    Protocol("snr1", "snr", snr_db=1.0),
    Protocol("snr10", "snr", snr_db=10.0),
    Protocol("snr20", "snr", snr_db=20.0),
    Protocol("gap30", "gap", snr_db=20.0, gap_frames=30),
    Protocol("gap60", "gap", snr_db=20.0, gap_frames=60),
    Protocol("gap120", "gap", snr_db=20.0, gap_frames=120),
    Protocol("jitter1cm", "jitter_cm", sigma_cm=1.0),
    Protocol("spikes", "spikes", sigma_cm=0.5),
    Protocol("occlusion", "occlusion", sigma_cm=0.5),
]
#: The synthetic faults (core.corruption), each on 0.5 cm of jitter: scored for what the add-on finds
#: and how it repairs it, apart from the protocols above.
FAULTS = {"flips": add_limb_flips, "swaps": add_limb_swaps, "jumps": add_joint_jumps}
FAULT_PROTOCOLS = [Protocol(name, name, sigma_cm=0.5) for name in FAULTS]
SOURCE_FPS = 120.0  # the BVH Frame Time 0.00833333 reads 120.00005


def decimation(fps: float) -> int | None:
    """The k for which every k-th frame of a 120 fps take is a take at ``fps``; None if there is none."""
    step = SOURCE_FPS / fps
    return int(round(step)) if abs(step - round(step)) < 1e-6 else None


def positions_at_rate(positions: np.ndarray, fps: float) -> np.ndarray:
    """A 120 fps take's joints at ``fps`` (exactly every k-th frame where k is whole)."""
    return resample(positions, SOURCE_FPS, fps)


def motion_at_rate(motion: Motion, fps: float) -> Motion:
    """A 120 fps take at a rate that divides 120: every k-th frame (Euler channels are not
    interpolated across their wraps)."""
    if fps == SOURCE_FPS:
        return motion
    k = decimation(fps)
    if k is None:
        raise ValueError(f"the rigged path runs at rates that divide {SOURCE_FPS:g} fps, not {fps:g}")
    return Motion(motion.skeleton, motion.channels[::k].copy(), motion.frame_time_s * k, motion.source)


def protocol_corruption(positions: np.ndarray, protocol: Protocol, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(noisy positions, NaN where missing; the missing mask)."""
    return protocol_faults(positions, protocol, seed)[:2]


def protocol_faults(positions: np.ndarray, protocol: Protocol, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(noisy positions, NaN where missing; the missing mask; the (frames, joints) a fault moved)."""
    rng = np.random.default_rng(seed)
    n_frames, n_joints = positions.shape[:2]
    missing = np.zeros((n_frames, n_joints), bool)
    if protocol.snr_db is not None:
        noisy, _ = add_jitter_snr(positions, protocol.snr_db, rng)
    else:
        noisy = add_jitter_cm(positions, protocol.sigma_cm, rng)
    if protocol.kind == "gap":
        missing = gap_mask(n_frames, n_joints, LEFT_KNEE, protocol.gap_frames, rng)
    elif protocol.kind == "spikes":
        noisy, _ = add_spikes(noisy, rng, rate=0.005, magnitude_cm=20.0)
    elif protocol.kind == "occlusion":
        missing = random_occlusion_mask(n_frames, n_joints, rng, 2.0, 5, 60)
    faults = np.zeros((n_frames, n_joints), bool)
    if protocol.kind in FAULTS:
        faulty, faults = FAULTS[protocol.kind](positions, rng)
        noisy = noisy + (faulty - positions)
    return np.where(missing[..., None], np.nan, noisy), missing, faults


@dataclass
class RiggedCase:
    """A take whose corruption is baked into the rig, as a user's armature has it: the corrupted
    joints solved into bone rotations (bones stay rigid), missing joints held where last seen."""

    clean: Motion
    noisy: Motion
    truth: np.ndarray  # (frames, 22, 3) cm, the clean take's joints
    missing: np.ndarray  # (frames, 22)
    rest_lengths: np.ndarray  # (22,) the rig's rest bone lengths, cm


def rigged_case(
    path: str | os.PathLike, protocol: Protocol, seed: int | None = None, fps: float = SOURCE_FPS
) -> RiggedCase:
    clean = motion_at_rate(read_bvh(path).frames(CMU_LEAD_IN_FRAMES), fps)
    truth = motion_model_positions(clean)
    seed = take_seed(Path(path).name, protocol) if seed is None else seed
    noisy, missing = protocol_corruption(truth, protocol, seed)
    seen = np.where(missing, 0, np.arange(len(noisy))[:, None])  # hold each lost joint at its last place
    held = noisy[np.maximum.accumulate(seen, axis=0), np.arange(noisy.shape[1])[None]]
    held = np.where(np.isfinite(held), held, truth[:1])  # lost from the first frame: the first clean frame
    translations, rotations = local_transforms(clean)
    resolved = CMU_BVH_JOINT_MAP.resolve(clean.skeleton.joint_names)
    noisy_motion = motion_from_pose(clean, *solve_pose(clean.skeleton, rotations, translations, held, resolved))
    rest = rest_bone_lengths(rest_model_positions(clean.skeleton, CMU_BVH_JOINT_MAP))
    return RiggedCase(clean, noisy_motion, truth, missing, rest)


def clean_rigged(case: RiggedCase, denoiser) -> np.ndarray:
    """What the add-on does to such a take, without Blender: joints -> model -> rest bone lengths ->
    planted feet held -> rotations solved from the noisy pose -> joints (frames, 22, 3) cm."""
    translations, rotations = local_transforms(case.noisy)
    positions = skeleton_model_positions(case.noisy.skeleton, rotations, translations, CMU_BVH_JOINT_MAP)
    missing = addon_missing(
        positions, case.missing, denoiser, case.rest_lengths, case.noisy.fps, check_bone_lengths=True
    )
    cleaned = addon_denoise(denoiser, positions, missing, case.rest_lengths, case.noisy.fps)
    resolved = CMU_BVH_JOINT_MAP.resolve(case.noisy.skeleton.joint_names)
    new_rot, new_trans = solve_pose(case.noisy.skeleton, rotations, translations, cleaned, resolved)
    return skeleton_model_positions(case.noisy.skeleton, new_rot, new_trans, CMU_BVH_JOINT_MAP)


def take_seed(name: str, protocol: Protocol) -> int:
    return zlib.crc32(f"{name}/{protocol.name}".encode())


def addon_missing(positions, missing, denoiser, rest_lengths, fps, check_bone_lengths=False) -> np.ndarray:
    """What the add-on hands its model as missing (Fill Gaps and Repair Faults, on by default): the
    lost joints, the spikes it detects and the faults of what a body cannot do, at the take's
    ``fps``. Fill Gaps' other check, bones off their rest length by 10%, is for rigs (where bones
    are rigid unless translation keys stretch them): a rigged take turns it on, and the protocols
    leave it out, since they jitter free joint positions and every short bone would fail it."""
    return missing | addon_faults(positions, missing, denoiser, rest_lengths, fps, check_bone_lengths)


def addon_faults(positions, missing, denoiser, rest_lengths, fps, check_bone_lengths=False) -> np.ndarray:
    """(frames, 22) the faults alone that :func:`addon_missing` adds (spikes and stretched bones among them)."""
    cm_per_unit = 1.0 / denoiser.body_scale(rest_lengths)
    found = detect_faults(positions, missing, rest_lengths, cm_per_unit, check_bone_lengths=check_bone_lengths, fps=fps)
    return np.logical_or.reduce(list(found.values()))


def addon_denoise(denoiser, positions, missing, rest_lengths, fps, gate: bool = True, feet: bool = True) -> np.ndarray:
    """The model as the add-on runs it after detection: told the rate, the seen joints taking the
    share of its correction that the take's jitter asks for, rest bone lengths enforced, planted
    feet held by that share (Keep Foot Contacts, on by default; ``feet``). ``gate=False``: the model
    alone, its whole correction taken, no gate and so no hold."""
    if gate:
        return denoiser.gated_denoise(
            positions, missing, rest_lengths, enforce_bone_lengths=True, fps=fps, keep_foot_contacts=feet
        )[0]
    return denoiser.denoise(positions, missing, rest_lengths, enforce_bone_lengths=True, fps=fps)
