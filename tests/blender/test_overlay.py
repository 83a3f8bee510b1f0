"""The comparison overlay: ghost curves drawn offscreen, the numbers, revert and accept, robustness."""

import bpy
import numpy as np
import pytest

from eld_blender.core.protocols import PROTOCOLS, rigged_case

from .conftest import disable_addon, enable_addon
from .takes import addon, fcurves, import_motion, keys_snapshot, same_keys

SNR10 = next(p for p in PROTOCOLS if p.name == "snr10")
CURVE = ('pose.bones["lShin"].rotation_euler', 0)


@pytest.fixture
def cleaned(blender, cmu_dir, tmp_path):
    case = rigged_case(cmu_dir / "02_01.bvh", SNR10)
    obj = import_motion(case.noisy, tmp_path, "noisy")
    bpy.ops.ed.undo_push(message="imported")
    before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT", True) == {"FINISHED"}
    return bpy.data.objects["noisy"], before


def _curve(obj, action=None):
    curves = addon("blender_io").action_fcurves(obj, action)
    fc = next(f for f in curves if (f.data_path, f.array_index) == CURVE)
    return addon("blender_io").curve_keys(fc).astype(float)


def test_ghost_colour_lies_along_the_original_and_normal_colour_along_the_cleaned_curve(cleaned, tmp_path):
    obj, _ = cleaned
    overlay = addon("overlay")
    plots = addon("plots")
    ghost_color, normal_color = (1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0)
    frames = (1.0, 200.0)
    ghosts = overlay.ghost_curves(obj, frames, ghost_color, width=2.0)
    assert len(ghosts) == len(overlay.visible_fcurves(obj))
    original = _curve(obj, obj.eld_original_action)
    now = _curve(obj)
    degrees = 180 / np.pi  # the Graph Editor shows rotations in degrees
    shown = (original[:, 0] >= frames[0] - 1) & (original[:, 0] <= frames[1] + 1)
    ghost = next(
        g for g in ghosts if len(g.points) == shown.sum() and np.allclose(g.points[:, 1], original[shown, 1] * degrees)
    )
    normal = overlay.Curve(now[shown] * [1.0, degrees], normal_color, 2.0)
    values = np.concatenate([ghost.points[:, 1], normal.points[:, 1]])
    view = (frames[0], values.min() - 1.0, frames[1], values.max() + 1.0)
    size = (600, 300)
    pixels = plots.render_pixels([ghost, normal], view, size, background=(0.0, 0.0, 0.0, 1.0))
    plots.save_png(pixels, tmp_path / "overlay.png")
    assert (tmp_path / "overlay.png").stat().st_size > 1000

    def colour_near(points, channel):
        px = overlay.graph_to_pixels(points, view, size)
        hits = 0
        for x, y in px:
            col, row = int(round(x)), int(round(y))
            window = pixels[max(row - 2, 0) : row + 3, max(col - 1, 0) : col + 2, channel]
            hits += window.max() > 0.5
        return hits / len(px)

    apart = np.abs(ghost.points[:200, 1] - normal.points[:200, 1]) > 6 * (view[3] - view[1]) / size[1]
    assert apart.sum() > 20  # frames where the two curves are clearly apart on the picture
    inside = (ghost.points[:200, 0] > frames[0] + 2) & (ghost.points[:200, 0] < frames[1] - 2) & apart
    assert colour_near(ghost.points[:200][inside], channel=0) > 0.95  # red along the original
    assert colour_near(normal.points[:200][inside], channel=2) > 0.95  # blue along the cleaned
    # and not the other way round: where they are apart, the original's pixels are not blue
    px = overlay.graph_to_pixels(ghost.points[:200][inside], view, size).round().astype(int)
    assert np.mean(pixels[px[:, 1], px[:, 0], 2] > 0.5) < 0.2


def test_most_changed_bones_are_listed_and_one_is_selected_and_framed(cleaned):
    obj, _ = cleaned
    summary = addon("blender_io").last_summary(obj)
    bones = summary["bones"]
    assert len(bones) == 22 and bones == sorted(bones, key=lambda b: -b["rms_cm"])
    top = bones[0]
    assert top["max_cm"] >= top["rms_cm"] > 0 and 1 <= top["max_frame"] <= summary["frame_end"]
    window = bpy.context.window_manager.windows[0]
    window.screen.areas[0].type = "GRAPH_EDITOR"  # give the window a Graph Editor to frame in
    with bpy.context.temp_override(window=window):
        assert bpy.ops.anim.eld_select_bone("EXEC_DEFAULT", bone=top["bone"]) == {"FINISHED"}
    assert addon("blender_io").selected_bone_names(obj) == {top["bone"]}
    selected = {fc.data_path.split('"')[1] for fc in fcurves(obj) if fc.select}
    assert selected == {top["bone"]}


def test_revert_is_undoable_and_accept_removes_the_copy(cleaned):
    obj, before = cleaned
    after = keys_snapshot(obj)
    bpy.ops.ed.undo_push(message="denoised")
    assert bpy.ops.anim.eld_revert("EXEC_DEFAULT", True) == {"FINISHED"}
    obj = bpy.data.objects["noisy"]
    assert same_keys(before, keys_snapshot(obj)) and obj.eld_original_action is None
    assert obj.animation_data.action.name == "noisy" and not obj.animation_data.action.use_fake_user
    bpy.ops.ed.undo()
    obj = bpy.data.objects["noisy"]
    assert same_keys(after, keys_snapshot(obj)) and obj.eld_original_action is not None
    assert bpy.ops.anim.eld_accept("EXEC_DEFAULT", True) == {"FINISHED"}
    assert obj.eld_original_action is None and "noisy (original)" not in bpy.data.actions
    assert same_keys(after, keys_snapshot(obj))
    assert not bpy.ops.anim.eld_revert.poll()


def test_comparison_survives_undo_redo_save_reload_and_re_enabling(cleaned, tmp_path):
    obj, _ = cleaned
    overlay = addon("overlay")
    count = len(overlay.ghost_curves(obj, (1, 300), (1, 0, 0, 1)))
    assert count > 100
    bpy.ops.ed.undo()
    bpy.ops.ed.redo()
    obj = bpy.data.objects["noisy"]
    assert len(addon("overlay").ghost_curves(obj, (1, 300), (1, 0, 0, 1))) == count
    path = tmp_path / "compare.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects["noisy"]
    assert obj.eld_original_action is not None and obj.eld_original_action.use_fake_user
    assert len(addon("overlay").ghost_curves(obj, (1, 300), (1, 0, 0, 1))) == count
    disable_addon()
    enable_addon()
    obj = bpy.data.objects["noisy"]
    assert len(addon("overlay").ghost_curves(obj, (1, 300), (1, 0, 0, 1))) == count
    with bpy.context.temp_override(active_object=None):
        addon("overlay").draw_handler()  # nothing to draw: returns quietly


def test_the_draw_handler_is_added_on_register_and_removed_on_unregister(blender):
    overlay = addon("overlay")
    assert overlay._handle is not None
    handle = overlay._handle
    disable_addon()
    assert overlay._handle is None
    with pytest.raises(ValueError):  # already removed: Blender no longer knows the handle
        bpy.types.SpaceGraphEditor.draw_handler_remove(handle, "WINDOW")
    enable_addon()
    assert addon("overlay")._handle is not None


def test_the_kept_original_belongs_to_its_action(cleaned, cmu_dir, tmp_path):
    obj, walk_before = cleaned
    walk = obj.animation_data.action
    other = rigged_case(cmu_dir / "05_06.bvh.gz", SNR10)
    run_obj = import_motion(other.noisy.frames(0, 300), tmp_path, "other")
    run = run_obj.animation_data.action
    bpy.context.view_layer.objects.active = obj
    addon("blender_io").assign_action(obj, run)  # the same armature now plays another action
    assert addon("blender_io").kept_original(obj) is None  # Walk's original is not Run's
    assert not bpy.ops.anim.eld_revert.poll()
    run_before = keys_snapshot(obj)
    assert bpy.ops.anim.eld_denoise("EXEC_DEFAULT") == {"FINISHED"}
    assert obj.eld_original_action.name == f"{run.name} (original)"
    assert bpy.ops.anim.eld_revert("EXEC_DEFAULT") == {"FINISHED"}
    assert same_keys(run_before, keys_snapshot(obj))
    assert f"{walk.name} (original)" in bpy.data.actions  # Walk's original is still kept
