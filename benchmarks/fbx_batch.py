"""The batch's overhead on an FBX take beyond the cleanup itself: a 3,000-frame Mixamo rig at 30 fps.

The take is real CMU takes joined end to end at 30 fps (``benchmarks.speed.joined_take``, with its
jitter), baked onto a Mixamo-named rig (``mixamorig:`` names, cm bones under an object scaled to
metres and turned +90 degrees about X, as FBX import leaves it, quaternions) and written with
Blender's own FBX exporter. The batch's worker function (``process_file``, in this process, after a
warm-up file) imports, cleans and writes it; the overhead is the file's time less the cleanup's own
(``denoise_armature``: read, model, solve, write of the keys), and the FBX is written as the batch
writes it (``fbx_io``: Blender's exporter, the curves from numpy). In the same run, as the baseline,
Blender's own FBX import and export of the same file, with the exporter options the batch uses.
Each is timed by its fastest of ``--repeat`` runs. The last line is one JSON object.

    .venv/bin/python -m benchmarks.fbx_batch [--frames 3000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

# isort: off
from tests.blender.conftest import enable_addon  # first: a throwaway user folder, bpy, the add-on as users get it
import bpy
import numpy as np

from benchmarks.speed import joined_take
from eld_blender.core.jointset import motion_model_positions
from tests.blender.rigs import STYLES, bake, build_rig, world_from_bvh_cm
from tests.blender.takes import addon

# isort: on

FPS = 30.0


def write_take(path: Path, n_frames: int) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_addon()
    style = STYLES["mixamo"]
    take = joined_take(n_frames, fps=FPS)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = int(FPS), 1.0
    obj = build_rig(style, take, "Armature")
    bake(obj, world_from_bvh_cm(motion_model_positions(take), style))
    addon("blender_io").export_fbx(path)


def round_trip_seconds(path: Path, out: Path) -> float:
    io = addon("blender_io")
    started = time.perf_counter()
    io.open_empty()
    io.import_fbx(path)
    io.export_fbx(out)
    return time.perf_counter() - started


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"Blender {bpy.app.version_string}, Python {sys.version.split()[0]}, numpy {np.__version__}")
    work = Path(tempfile.mkdtemp(prefix="eld_bench_fbx_"))
    source = work / "mixamo_take.fbx"
    write_take(source, args.frames)
    batch = addon("batch")
    options = batch.Options(batch.DenoiseOptions(threads=1))
    batch.process_file(source, work / "warm-up.fbx", options)  # the model's session and the importer's first load
    runs, round_trips = [], []
    for k in range(args.repeat):
        record = batch.process_file(source, work / f"cleaned-{k}.fbx", options)
        if record["status"] != "ok":
            raise SystemExit(f"the batch failed: {record['error']}")
        cleanup = sum(r["seconds"] for r in record["per_armature"])
        runs.append(
            (record["seconds"] - cleanup, record["seconds"], cleanup, record["frames"], record["fbx_written_by"])
        )
        round_trips.append(round_trip_seconds(source, work / f"round-trip-{k}.fbx"))
    overhead, total, cleanup, frames, written_by = min(runs)
    round_trip = min(round_trips)
    print(f"{frames} frames at {FPS:g} fps, Mixamo rig: file {total:.2f} s = cleanup {cleanup:.2f} s + overhead "
          f"{overhead:.2f} s (FBX import, export, scene reset); written by {written_by}")  # fmt: skip
    print(f"baseline, Blender's FBX import + export alone: {round_trip:.2f} s; overhead / baseline "
          f"{overhead / round_trip:.2f}x; target: overhead under 1 s")  # fmt: skip
    print(json.dumps(dict(frames=frames, fps=FPS, file_s=total, cleanup_s=cleanup, overhead_s=overhead,
                          round_trip_s=round_trip, overhead_vs_round_trip=overhead / round_trip,
                          written_by=written_by)))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
