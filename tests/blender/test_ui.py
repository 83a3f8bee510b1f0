"""The panels draw (into a recording layout: headless Blender draws no UI) before and after a run."""

import bpy

from .takes import addon, import_bvh


class RecordingLayout:
    """Stands in for ``bpy.types.UILayout``: records labels, properties and operators."""

    def __init__(self, log=None):
        self.log = [] if log is None else log

    def label(self, text="", icon="NONE"):
        self.log.append(("label", text))

    def prop(self, data, name, **_):
        assert hasattr(data, name), name  # the property exists on the data it is drawn from
        self.log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, **_):
        assert hasattr(data, name) and hasattr(search_data, search_name)
        self.log.append(("prop_search", name))

    def operator(self, idname, **_):
        module, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, module), name), idname  # a registered operator
        self.log.append(("operator", idname))
        return type("Properties", (), {})()

    def row(self, **_):
        return RecordingLayout(self.log)

    column = box = row


def _texts(log):
    return " | ".join(text for kind, text in log if kind in ("label", "operator", "prop"))


def test_panels_show_the_armature_the_map_the_model_and_after_a_run_its_summary(blender, cmu_dir, tmp_path):
    ui = addon("ui")
    empty = RecordingLayout()
    ui.draw_denoise_panel(empty, bpy.context)
    assert ("label", "Select an armature") in empty.log
    import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    before = RecordingLayout()
    loaded = dict(addon("inference")._loaded)
    ui.draw_denoise_panel(before, bpy.context)
    assert addon("inference")._loaded == loaded  # a draw loads no model
    text = _texts(before.log)
    assert "Armature: 02_01" in text and "Action: 02_01" in text and "Frames 1-344 at 120 fps" in text
    assert "Joints mapped: 22 of 22" in text and "Model: eld" in text
    assert "anim.eld_denoise" in text and "Last run" not in text
    assert ("prop", "keep_foot_contacts") in before.log and ("prop", "fill_gaps") in before.log
    compare = RecordingLayout()
    ui.draw_compare_panel(compare, bpy.context)
    assert "No kept original" in _texts(compare.log)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    after = RecordingLayout()
    ui.draw_denoise_panel(after, bpy.context)
    text = _texts(after.log)
    assert "Last run" in text and "344 frames" in text and "Correction: mean" in text and "Bone-length error" in text
    assert "Model: eld 0.1.0 (120-frame windows)" in text
    compare = RecordingLayout()
    ui.draw_compare_panel(compare, bpy.context)
    text = _texts(compare.log)
    assert "show_compare" in text and "anim.eld_revert" in text and "anim.eld_accept" in text
    assert sum(kind == "operator" and t == "anim.eld_select_bone" for kind, t in compare.log) == 5


def test_the_custom_joint_map_is_editable_in_the_panel(blender, cmu_dir, tmp_path):
    obj = import_bvh(cmu_dir / "02_01.bvh", tmp_path)
    assert bpy.ops.anim.eld_joint_map_from_preset("EXEC_DEFAULT", preset="AUTO") == {"FINISHED"}
    assert bpy.context.scene.eld_settings.joint_map == "CUSTOM"
    layout = RecordingLayout()
    addon("ui").draw_denoise_panel(layout, bpy.context)
    assert sum(kind == "prop_search" for kind, _ in layout.log) == len(obj.data.eld_joint_map) == 22
