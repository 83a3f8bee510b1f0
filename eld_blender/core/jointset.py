"""The model's joint set and joint maps from an armature's bones onto it (pure numpy).

The CMU BVH takes (cgspeed "Daz-friendly" conversion) have 43 joints, of which 17 move; fingers,
eyes, collars and buttocks are constant. The model sees those 17 moving joints plus 5 end points
that fix the orientation of the leaf segments (head, hands, feet): 22 joints, 66 inputs.

Relation to the paper's 31-joint ASF skeleton (93 inputs = 31 joints x 3). Each model joint is a
point of an ASF bone (its start, "head", or its end, "tail"), as listed in :data:`ASF_JOINT_MAP`:

    model joint   BVH (cgspeed)        ASF (paper)            where
    hip           hip                  root                   pelvis
    abdomen       abdomen              upperback start        lower spine
    chest         chest                thorax start           mid spine
    neck          neck                 upperneck start        base of the neck
    head          head                 head start             base of the skull
    head_end      head tail (eyes)     head end               top/front of the head
    r/lShldr      r/lShldr             r/lhumerus start       shoulder
    r/lForeArm    r/lForeArm           r/lradius start        elbow
    r/lHand       r/lHand              r/lhand start          wrist (ASF's "wrist" bone is the
                                                              lower forearm: radius 19 + 9.5 cm)
    r/lHand_end   r/lHand tail         r/lfingers end         knuckles
    r/lThigh      r/lThigh             r/lfemur start         hip joint
    r/lShin       r/lShin              r/ltibia start         knee
    r/lFoot       r/lFoot              r/lfoot start          ankle
    r/lFoot_end   r/lFoot end site     r/ltoes start          ball of the foot

Of the paper's 31 bone starts, 12 are not model joints: lowerback and l/rhipjoint (they start at the
root), lowerneck (between chest and neck), l/rclavicle (their ends are the shoulders; the BVH's
collars do not move), l/rwrist (mid-forearm), l/rfingers (mid-hand) and l/rthumb (the BVH's fingers
do not move); 3 bone ends are added (head, both fingers): 31 - 12 + 3 = 22.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .skeleton import Motion, Skeleton, forward_kinematics, local_transforms, tail_positions

# name, parent (within the model set), the CMU BVH bone point, the ASF bone point
_JOINT_TABLE = (
    ("hip", None, ("hip", "head"), ("root", "head")),
    ("abdomen", "hip", ("abdomen", "head"), ("upperback", "head")),
    ("chest", "abdomen", ("chest", "head"), ("thorax", "head")),
    ("neck", "chest", ("neck", "head"), ("upperneck", "head")),
    ("head", "neck", ("head", "head"), ("head", "head")),
    ("head_end", "head", ("head", "tail"), ("head", "tail")),
    ("rShldr", "chest", ("rShldr", "head"), ("rhumerus", "head")),
    ("rForeArm", "rShldr", ("rForeArm", "head"), ("rradius", "head")),
    ("rHand", "rForeArm", ("rHand", "head"), ("rhand", "head")),
    ("rHand_end", "rHand", ("rHand", "tail"), ("rfingers", "tail")),
    ("lShldr", "chest", ("lShldr", "head"), ("lhumerus", "head")),
    ("lForeArm", "lShldr", ("lForeArm", "head"), ("lradius", "head")),
    ("lHand", "lForeArm", ("lHand", "head"), ("lhand", "head")),
    ("lHand_end", "lHand", ("lHand", "tail"), ("lfingers", "tail")),
    ("rThigh", "hip", ("rThigh", "head"), ("rfemur", "head")),
    ("rShin", "rThigh", ("rShin", "head"), ("rtibia", "head")),
    ("rFoot", "rShin", ("rFoot", "head"), ("rfoot", "head")),
    ("rFoot_end", "rFoot", ("rFoot", "tail"), ("rtoes", "head")),
    ("lThigh", "hip", ("lThigh", "head"), ("lfemur", "head")),
    ("lShin", "lThigh", ("lShin", "head"), ("ltibia", "head")),
    ("lFoot", "lShin", ("lFoot", "head"), ("lfoot", "head")),
    ("lFoot_end", "lFoot", ("lFoot", "tail"), ("ltoes", "head")),
)

MODEL_JOINTS: tuple[str, ...] = tuple(row[0] for row in _JOINT_TABLE)
MODEL_PARENTS: npt.NDArray[np.int64] = np.array(
    [-1 if row[1] is None else MODEL_JOINTS.index(row[1]) for row in _JOINT_TABLE], dtype=np.int64
)
ROOT_JOINT = 0
#: The paper's missing-marker experiment drops the knee: the lShin joint here.
LEFT_KNEE = MODEL_JOINTS.index("lShin")
#: The 17 joints that move in the CMU BVH data (the others are end points).
MOVING_JOINTS: tuple[str, ...] = tuple(n for n in MODEL_JOINTS if not n.endswith("_end"))
#: Each leg and arm: (the joint at its top, its knee or elbow, the joints below that), the limbs a
#: solver flips about the thigh or upper arm.
LIMBS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("rThigh", "rShin", ("rFoot", "rFoot_end")),
    ("lThigh", "lShin", ("lFoot", "lFoot_end")),
    ("rShldr", "rForeArm", ("rHand", "rHand_end")),
    ("lShldr", "lForeArm", ("lHand", "lHand_end")),
)

BONE_POINT_ENDS = ("head", "tail")


@dataclass(frozen=True)
class BonePoint:
    """A point of an armature bone: its head (the joint) or its tail."""

    bone: str
    end: str = "head"

    def __post_init__(self) -> None:
        if self.end not in BONE_POINT_ENDS:
            raise ValueError(f"bone point end must be 'head' or 'tail', not {self.end!r}")


@dataclass(frozen=True)
class ResolvedJointMap:
    """A joint map resolved against one armature's bone list, ready for vectorised gathers."""

    bone_index: npt.NDArray[np.int64]  # (model joints,) bone index, -1 where missing
    use_tail: npt.NDArray[np.bool_]  # (model joints,)
    missing: tuple[str, ...]  # model joints with no bone
    unknown_bones: tuple[str, ...]  # bones the map names that the armature lacks

    @property
    def mapped(self) -> npt.NDArray[np.bool_]:
        return self.bone_index >= 0

    def bones_used(self, parents: npt.NDArray) -> npt.NDArray[np.bool_]:
        """(bones,) the mapped bones and every bone above them: all that places the model joints
        (a rig's fingers and face bones are not among them)."""
        used = np.zeros(len(parents), dtype=bool)
        for bone in self.bone_index[self.mapped]:
            b = int(bone)
            while b >= 0 and not used[b]:
                used[b] = True
                b = int(parents[b])
        return used

    def gather(self, heads: npt.NDArray, tails: npt.NDArray) -> npt.NDArray[np.float64]:
        """(..., bones, 3) heads and tails -> (..., model joints, 3), in C order (forward_kinematics
        gives views with the frames innermost); NaN for missing joints."""
        safe = np.maximum(self.bone_index, 0)
        points = np.where(self.use_tail[:, None], tails[..., safe, :], heads[..., safe, :])
        return np.ascontiguousarray(np.where(self.mapped[:, None], points, np.nan))


@dataclass(frozen=True)
class JointMap:
    """Maps model joints onto bone points of an armature. Unmapped model joints are missing;
    bones the map does not name are left alone."""

    points: dict[str, BonePoint] = field(default_factory=dict)
    name: str = "custom"

    def __post_init__(self) -> None:
        unknown = set(self.points) - set(MODEL_JOINTS)
        if unknown:
            raise ValueError(f"not model joints: {sorted(unknown)}")

    def resolve(self, bone_names: tuple[str, ...] | list[str]) -> ResolvedJointMap:
        index = {name: i for i, name in enumerate(bone_names)}
        bone_index = -np.ones(len(MODEL_JOINTS), dtype=np.int64)
        use_tail = np.zeros(len(MODEL_JOINTS), dtype=bool)
        unknown = []
        for j, joint in enumerate(MODEL_JOINTS):
            point = self.points.get(joint)
            if point is None:
                continue
            if point.bone not in index:
                unknown.append(point.bone)
                continue
            bone_index[j] = index[point.bone]
            use_tail[j] = point.end == "tail"
        missing = tuple(MODEL_JOINTS[j] for j in np.flatnonzero(bone_index < 0))
        return ResolvedJointMap(bone_index, use_tail, missing, tuple(unknown))


CMU_BVH_JOINT_MAP = JointMap({row[0]: BonePoint(*row[2]) for row in _JOINT_TABLE}, name="cmu_bvh")
ASF_JOINT_MAP = JointMap({row[0]: BonePoint(*row[3]) for row in _JOINT_TABLE}, name="cmu_asf")


def skeleton_model_positions(
    skeleton: Skeleton, rotations: npt.NDArray, translations: npt.NDArray | None, joint_map: JointMap
) -> npt.NDArray[np.float64]:
    """Model-joint world positions (frames, 22, 3) of a posed skeleton; NaN for unmapped joints."""
    positions, world_rot = forward_kinematics(skeleton, rotations, translations)
    tails = tail_positions(skeleton, positions, world_rot)
    return joint_map.resolve(skeleton.joint_names).gather(positions, tails)


def rest_model_positions(skeleton: Skeleton, joint_map: JointMap) -> npt.NDArray[np.float64]:
    """Model-joint positions (22, 3) in the skeleton's rest pose."""
    eye = np.broadcast_to(np.eye(3), (1, skeleton.n_joints, 3, 3))
    return skeleton_model_positions(skeleton, eye, None, joint_map)[0]


def motion_model_positions(motion: Motion, joint_map: JointMap = CMU_BVH_JOINT_MAP) -> npt.NDArray[np.float64]:
    """Model-joint world positions (frames, 22, 3) of a BVH/AMC take, in its own axes and units."""
    translations, rotations = local_transforms(motion)
    return skeleton_model_positions(motion.skeleton, rotations, translations, joint_map)
