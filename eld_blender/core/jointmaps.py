"""Joint-map presets for common rig namings, and picking one for an armature (pure numpy).

Each preset names, for every model joint, a bone point of that naming. Bone names are matched
ignoring case and any namespace prefix an exporter adds ("mixamorig:Hips", "mixamorig1:Hips",
"Armature|Hips" all match "Hips"). The spine joints are chosen by height: the CMU abdomen sits
about 20 cm above the hip joint centre and the chest about 32 cm, the base of the neck about 55 cm.
"""

from __future__ import annotations

import re

from .jointset import CMU_BVH_JOINT_MAP, MODEL_JOINTS, BonePoint, JointMap, ResolvedJointMap


def _sided(table: dict[str, tuple[str, str]], left: str, right: str) -> dict[str, tuple[str, str]]:
    """Expand ``{"Shldr": ("{s}Arm", "head")}`` style rows into the r/l model joints."""
    out = {}
    for joint, (bone, end) in table.items():
        if joint[0].isupper():  # a sided joint such as "Shldr": one row per side
            out["r" + joint] = (bone.format(s=right), end)
            out["l" + joint] = (bone.format(s=left), end)
        else:
            out[joint] = (bone, end)
    return out


def _preset(name: str, rows: dict[str, tuple[str, str]]) -> JointMap:
    assert set(rows) == set(MODEL_JOINTS), sorted(set(MODEL_JOINTS) ^ set(rows))
    return JointMap({joint: BonePoint(*rows[joint]) for joint in MODEL_JOINTS}, name=name)


MIXAMO_JOINT_MAP = _preset(
    "mixamo",
    _sided(
        {
            "hip": ("Hips", "head"),
            "abdomen": ("Spine1", "head"),
            "chest": ("Spine2", "head"),
            "neck": ("Neck", "head"),
            "head": ("Head", "head"),
            "head_end": ("Head", "tail"),
            "Shldr": ("{s}Arm", "head"),
            "ForeArm": ("{s}ForeArm", "head"),
            "Hand": ("{s}Hand", "head"),
            "Hand_end": ("{s}HandMiddle1", "head"),
            "Thigh": ("{s}UpLeg", "head"),
            "Shin": ("{s}Leg", "head"),
            "Foot": ("{s}Foot", "head"),
            "Foot_end": ("{s}ToeBase", "head"),
        },
        left="Left",
        right="Right",
    ),
)

#: SMPL / SMPL-X joint names as the SMPL-X Blender add-on names its bones.
SMPL_JOINT_MAP = _preset(
    "smpl",
    _sided(
        {
            "hip": ("pelvis", "head"),
            "abdomen": ("spine2", "head"),
            "chest": ("spine3", "head"),
            "neck": ("neck", "head"),
            "head": ("head", "head"),
            "head_end": ("head", "tail"),
            "Shldr": ("{s}_shoulder", "head"),
            "ForeArm": ("{s}_elbow", "head"),
            "Hand": ("{s}_wrist", "head"),
            "Hand_end": ("{s}_wrist", "tail"),
            "Thigh": ("{s}_hip", "head"),
            "Shin": ("{s}_knee", "head"),
            "Foot": ("{s}_ankle", "head"),
            "Foot_end": ("{s}_foot", "head"),
        },
        left="left",
        right="right",
    ),
)

#: Unreal Engine mannequin naming (also used by many game rigs and retargeting tools).
UNREAL_JOINT_MAP = _preset(
    "unreal",
    _sided(
        {
            "hip": ("pelvis", "head"),
            "abdomen": ("spine_02", "head"),
            "chest": ("spine_03", "head"),
            "neck": ("neck_01", "head"),
            "head": ("head", "head"),
            "head_end": ("head", "tail"),
            "Shldr": ("upperarm_{s}", "head"),
            "ForeArm": ("lowerarm_{s}", "head"),
            "Hand": ("hand_{s}", "head"),
            "Hand_end": ("middle_01_{s}", "head"),
            "Thigh": ("thigh_{s}", "head"),
            "Shin": ("calf_{s}", "head"),
            "Foot": ("foot_{s}", "head"),
            "Foot_end": ("ball_{s}", "head"),
        },
        left="l",
        right="r",
    ),
)

PRESETS: dict[str, JointMap] = {
    m.name: m for m in (CMU_BVH_JOINT_MAP, MIXAMO_JOINT_MAP, SMPL_JOINT_MAP, UNREAL_JOINT_MAP)
}

_PREFIX = re.compile(r"^.*[:|]")


def bare_name(bone_name: str) -> str:
    """A bone name without its namespace prefix, lower case: "mixamorig:LeftArm" -> "leftarm"."""
    return _PREFIX.sub("", bone_name).lower()


def preset_for_bones(preset: JointMap, bone_names: list[str] | tuple[str, ...]) -> JointMap:
    """``preset`` with its bone names replaced by the armature's own spelling of them."""
    spelled = {}
    for name in bone_names:
        spelled.setdefault(bare_name(name), name)
    points = {}
    for joint, point in preset.points.items():
        bone = point.bone if point.bone in bone_names else spelled.get(bare_name(point.bone))
        if bone is not None:
            points[joint] = BonePoint(bone, point.end)
    return JointMap(points, name=preset.name)


def auto_joint_map(bone_names: list[str] | tuple[str, ...]) -> JointMap:
    """The preset that maps the most model joints onto these bones (ties go to the first listed)."""
    best = None
    for preset in PRESETS.values():
        candidate = preset_for_bones(preset, bone_names)
        if best is None or len(candidate.points) > len(best.points):
            best = candidate
    return best


#: Fewer mapped model joints than this and the model has too little to go on.
MIN_MAPPED_JOINTS = 12


class JointMapError(ValueError):
    """No usable joint map: an unknown preset, or too few model joints found on the rig."""


def joint_map_from_names(names: list[str] | tuple[str, ...], preset: str = "AUTO") -> JointMap:
    """A preset's joint map ("AUTO": the best one) spelled with these bone names."""
    if preset == "AUTO":
        return auto_joint_map(names)
    if preset not in PRESETS:
        raise JointMapError(f"unknown joint-map preset {preset!r}; choose AUTO or one of {', '.join(PRESETS)}")
    return preset_for_bones(PRESETS[preset], names)


def require_enough_joints(resolved: ResolvedJointMap, rig_name: str) -> None:
    """Raise :class:`JointMapError` unless the hips and at least :data:`MIN_MAPPED_JOINTS` are mapped."""
    mapped = int(resolved.mapped.sum())
    if mapped < MIN_MAPPED_JOINTS or not resolved.mapped[0]:
        raise JointMapError(
            f"only {mapped} of the model's {len(MODEL_JOINTS)} joints are mapped to bones of {rig_name!r} "
            f"(missing: {', '.join(resolved.missing)}); choose a joint-map preset or edit the custom map"
        )
