"""Joint-map presets and the automatic choice."""

import pytest

from eld_blender.core.bvh import read_bvh
from eld_blender.core.jointmaps import PRESETS, auto_joint_map, bare_name, preset_for_bones
from eld_blender.core.jointset import MODEL_JOINTS


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_maps_every_model_joint(name):
    assert set(PRESETS[name].points) == set(MODEL_JOINTS)


def test_cmu_bvh_bones_choose_the_cmu_preset(cmu_dir):
    names = read_bvh(cmu_dir / "02_01.bvh").skeleton.joint_names
    chosen = auto_joint_map(names)
    assert chosen.name == "cmu_bvh" and len(chosen.points) == 22
    assert not chosen.resolve(names).missing


def test_mixamo_names_match_with_any_namespace_and_case():
    bones = [p.bone for p in PRESETS["mixamo"].points.values()]
    for prefix in ("mixamorig:", "mixamorig1:", "Armature|", ""):
        names = [prefix + b for b in bones] + [prefix + "LeftHandThumb1"]
        chosen = auto_joint_map(names)
        assert chosen.name == "mixamo"
        assert not chosen.resolve(names).missing
    assert bare_name("mixamorig:LeftArm") == "leftarm"
    upper = preset_for_bones(PRESETS["mixamo"], [b.upper() for b in bones])
    assert len(upper.points) == 22


def test_smpl_and_unreal_names_are_recognised():
    for preset in ("smpl", "unreal"):
        names = sorted({p.bone for p in PRESETS[preset].points.values()}) + ["jaw", "root"]
        assert auto_joint_map(names).name == preset


def test_a_partial_rig_maps_what_it_has():
    names = ["Hips", "Spine1", "Spine2", "Neck", "Head", "LeftUpLeg", "LeftLeg", "LeftFoot"]
    chosen = auto_joint_map(names)
    assert chosen.name == "mixamo"
    missing = chosen.resolve(names).missing
    assert "rShldr" in missing and "lShin" not in missing
