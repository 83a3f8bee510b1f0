"""Speed of "Denoise Selected Action" on a 10,000-frame take, against Blender's own Butterworth.

The take is real CMU takes of the data's 43-bone skeleton joined end to end (lead-ins dropped), at
``--fps`` (every k-th frame of the 120 fps captures), with 1 degree of jitter on every rotation
channel and 0.5 cm on the root's position (a clean take would skip the model: there is nothing to
remove), imported with Blender's BVH importer. The operator runs on it with the shipped model; each stage's
time is printed (read, detect, infer, enforce, solve, plan, write). In the same run Blender's
built-in ``graph.butterworth_smooth`` smooths a copy of the same action, and the ratio is printed.
Both run ``--repeat`` times, in turn, each on a fresh copy of the imported action, and each is
timed by its fastest run (as ``timeit`` does: on a shared machine the slower runs measure the
neighbours); the stages printed are those of the operator's fastest run.
With ``--memory-frames N`` (default 100,000) a second take of N frames is denoised and the extra
memory measured: the peak of numpy/Python allocations during the operator (tracemalloc) and the
peak resident size during the operator over the resident size just before it (the kernel's peak
is reset first, so that the 10,000-frame run before it does not hide it). The first line names the
Blender, Python and numpy it ran on; the last line is one JSON object. Run it in the environment of
the Blender to measure (`make bench` runs 5.0 and 5.3):

    .venv/bin/python -m benchmarks.speed [--frames 10000] [--memory-frames 100000] [--fps 30]   # Blender 5.0
    .venv-bpy53/bin/python -m benchmarks.speed [--frames 10000] [--memory-frames 100000]   # Blender 5.3
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from eld_blender.core.bvh import read_bvh, write_bvh
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.skeleton import Motion

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"
TAKES = ["14_12.bvh.gz", "14_30.bvh.gz", "14_29.bvh.gz", "02_10.bvh.gz", "14_17.bvh.gz", "02_01.bvh"]


def joined_take(n_frames: int, fps: float = 120.0, seed: int = 0) -> Motion:
    """``n_frames`` at ``fps`` (a rate that divides 120) of the takes joined, jittered."""
    step = 120.0 / fps
    if abs(step - round(step)) > 1e-9:
        raise SystemExit(f"--fps must divide 120 (every k-th frame of the captures), not {fps:g}")
    step = int(round(step))
    motions = [read_bvh(DATA / t) for t in TAKES]
    names = motions[0].skeleton.joint_names
    assert all(m.skeleton.joint_names == names for m in motions)
    parts, total = [], 0
    while total < n_frames * step:
        for m in motions:
            parts.append(m.channels[CMU_LEAD_IN_FRAMES:])
            total += len(parts[-1])
    channels = np.concatenate(parts)[: n_frames * step : step].copy()
    skeleton = motions[0].skeleton
    rng = np.random.default_rng(seed)
    rotations = skeleton.rotation_channels[skeleton.rotation_channels >= 0]
    channels[:, rotations] += rng.normal(0.0, 1.0, (len(channels), len(rotations)))  # degrees
    root = skeleton.position_channels[0][skeleton.position_channels[0] >= 0]
    channels[:, root] += rng.normal(0.0, 0.5, (len(channels), len(root)))  # cm
    return Motion(skeleton, channels, motions[0].frame_time_s * step)


def import_take(bpy, motion: Motion, work: Path):
    path = work / f"joined_{motion.n_frames}.bvh"
    write_bvh(motion, path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    import addon_utils  # Blender's own module (bpy is imported)

    from tools.dev_extension import ADDON_MODULE as ADDON

    addon_utils.enable(ADDON, default_set=True)
    start = time.perf_counter()
    bpy.ops.import_anim.bvh(filepath=str(path), update_scene_fps=True, update_scene_duration=True)
    return bpy.context.object, time.perf_counter() - start


def use_action(obj, action) -> None:
    obj.animation_data.action = action
    if hasattr(obj.animation_data, "action_slot") and obj.animation_data.action_slot is None and len(action.slots):
        obj.animation_data.action_slot = action.slots[0]


def butterworth_seconds(bpy, obj, action) -> float:
    """Blender's own Butterworth smoothing of every key of ``action``, in a Graph Editor."""
    from bl_ext.user_default.eld_blender.blender_io import action_fcurves

    use_action(obj, action)
    window = bpy.context.window_manager.windows[0]
    area = window.screen.areas[0]
    area.type = "GRAPH_EDITOR"
    region = next(r for r in area.regions if r.type == "WINDOW")
    area.spaces.active.dopesheet.show_only_selected = False
    for fc in action_fcurves(obj):
        fc.select = True
        fc.keyframe_points.foreach_set("select_control_point", np.ones(len(fc.keyframe_points), dtype=bool))
    with bpy.context.temp_override(window=window, area=area, region=region):
        start = time.perf_counter()
        result = bpy.ops.graph.butterworth_smooth()
        seconds = time.perf_counter() - start
    assert result == {"FINISHED"}, result
    return seconds


def _status_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0  # kB
    raise KeyError(field)


def reset_peak_rss() -> float:
    """The resident size now, in MB, with the kernel's peak (VmHWM) reset to it: the peak read
    afterwards is that of what runs next, not of anything before (Linux 4.0+ ``clear_refs``)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    return _status_mb("VmRSS")


def peak_rss_mb() -> float:
    return _status_mb("VmHWM")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--memory-frames", type=int, default=100_000, help="0 skips the memory run")
    parser.add_argument(
        "--repeat", type=int, default=9, help="runs of each side; the fastest counts (this machine is noisy)"
    )
    parser.add_argument("--fps", type=float, default=120.0, help="the take's rate: 120 divided by a whole number")
    args = parser.parse_args(argv)

    from demo.run_demo import start_blender

    bpy, user = start_blender()
    work = Path(tempfile.mkdtemp(prefix="eld_bench_"))
    try:
        obj, import_s = import_take(bpy, joined_take(args.frames, args.fps), work)
        imported = obj.animation_data.action
        from bl_ext.user_default.eld_blender.core.options import DenoiseOptions
        from bl_ext.user_default.eld_blender.denoise import denoise_armature
        from bl_ext.user_default.eld_blender.inference import load_model

        load_model("eld")  # the session is created once per model and cached, as in a Blender session
        runs, butterworth_runs = [], []
        for _ in range(args.repeat):
            use_action(obj, imported.copy())  # the same keys each time
            runs.append(denoise_armature(obj, DenoiseOptions(keep_original=False)))
            butterworth_runs.append(butterworth_seconds(bpy, obj, imported.copy()))
        summary = min(runs, key=lambda r: r["seconds"])
        butterworth_s = min(butterworth_runs)
        stages = summary["timings"]
        total_s = summary["seconds"]
        print(f"Blender {bpy.app.version_string}, Python {sys.version.split()[0]}, numpy {np.__version__}")
        print(f"take: {args.frames} frames at {args.fps:g} fps, {len(obj.pose.bones)} bones ({len(TAKES)} CMU "
              f"takes joined, 1 degree of jitter; the model's share {summary['jitter_share']:.0%})")  # fmt: skip
        print(f"  fastest of {args.repeat} runs each; operator runs "
              + ", ".join(f"{r['seconds']:.3f}" for r in runs) + " s, Butterworth runs "
              + ", ".join(f"{t:.3f}" for t in butterworth_runs) + " s")  # fmt: skip
        print(f"  BVH import (not counted)   {import_s:7.3f} s")
        for name in ("read", "detect", "infer", "enforce", "solve", "measure", "plan", "write"):
            print(f"  {name:26s} {stages.get(name, 0.0):7.3f} s")
        print(f"  operator total             {total_s:7.3f} s  (read path: {summary['read_path']})")
        print(f"  graph.butterworth_smooth   {butterworth_s:7.3f} s")
        print(f"  ratio                      {total_s / butterworth_s:7.2f}x")
        record = dict(
            blender=bpy.app.version_string,
            python=sys.version.split()[0],
            numpy=np.__version__,
            frames=args.frames,
            fps=args.fps,
            total_s=total_s,
            butterworth_s=butterworth_s,
            ratio=total_s / butterworth_s,
            repeat=args.repeat,
            total_runs_s=[r["seconds"] for r in runs],
            butterworth_runs_s=butterworth_runs,
            stages=stages,
            read_path=summary["read_path"],
        )
        if args.memory_frames:
            obj, _ = import_take(bpy, joined_take(args.memory_frames, args.fps), work)
            rss_before = reset_peak_rss()
            tracemalloc.start()
            big = denoise_armature(obj, DenoiseOptions(keep_original=False))
            _, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            rss_growth = peak_rss_mb() - rss_before
            print(f"memory: {args.memory_frames} frames in {big['seconds']:.1f} s, peak allocations "
                  f"{peak / 1e6:.0f} MB, peak resident growth {rss_growth:.0f} MB")  # fmt: skip
            record.update(memory_frames=args.memory_frames, memory_peak_mb=peak / 1e6, rss_growth_mb=rss_growth,
                          memory_total_s=big["seconds"])  # fmt: skip
        print(json.dumps(record))
    finally:
        shutil.rmtree(user, ignore_errors=True)
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
