"""Headless batch cleanup of a mocap library: .bvh, .fbx and .blend files and folders.

    python -m eld_blender.batch INPUT... -o DIR [options]
    blender -b --python-exit-code 1 --python eld_blender/batch.py -- INPUT... -o DIR [options]

Both forms run this one entry point with the same behaviour. Each output keeps its input's format
and relative path under DIR; inputs are only read. Outputs are written to a temporary name beside
their target and renamed, so an interrupted run leaves no half-written file (``--skip-existing``
resumes it). Progress goes to stderr, the report (``--report``) to JSON; the exit code is 0 when
every file succeeded (or was skipped), 1 when any failed, 2 for bad usage.

* .bvh: read and written by the add-on's own BVH reader and writer (the file's hierarchy, channel
  layout, units and Y-up axes are kept, which Blender's BVH exporter does not), cleaned by the
  same core path as the operator (``core.cleanup.clean_take``) with the rig seen Z up as Blender's
  importer shows it.
* .fbx: Blender's FBX importer, the operator's worker (``denoise.denoise_armature``) on every
  animated armature, Blender's FBX exporter.
* .blend: opened, every animated armature cleaned by the operator's worker (the original action
  kept with a fake user, as the operator does), saved as a copy.

``--jobs N`` cleans N files at once, each on one core: this process and N - 1 worker processes of
the same form (``python -m ...`` or ``blender -b ...``), each taking the next file when it is done;
a worker that dies marks its file failed and is replaced. The default (``--jobs 0``) is one file
per core; only when there are fewer files than cores does a file get several (its model batches
and pose blocks then run side by side). Whole files side by side scale better than one file's
work split over the cores, which waits on its single-threaded stages.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a file: blender -b --python eld_blender/batch.py -- ...
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from eld_blender.batch import main, script_arguments

    sys.exit(main(script_arguments(sys.argv)))

import argparse
import json
import os
import re
import selectors
import signal
import subprocess
import threading
import time
import traceback
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace

import numpy as np

FORMATS = (".bvh", ".fbx", ".blend")
RECORD_PREFIX = "ELD-BATCH-RECORD "
#: The exit code of a run stopped by a signal, as a shell reports it: 128 + the signal's number
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
_PARTIAL = re.compile(r"^\..*\.partial-(\d+)")  # the temporary names of outputs and reports, with their pid


class Interrupted(BaseException):
    """A signal asked the run to stop (a BaseException, so that no file's ``except Exception`` keeps going)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


class _Stop:
    """The run's stop request: the first SIGINT or SIGTERM sets it and interrupts the main thread; the
    lanes take no file once it is set; a second signal ends the process at once."""

    def __init__(self):
        self.event = threading.Event()
        self.signum: int | None = None
        self.children: list[subprocess.Popen] = []

    def handle(self, signum, frame) -> None:
        if self.event.is_set():  # a second Ctrl-C: no more waiting for anything
            for proc in list(self.children):
                proc.kill()
            os._exit(EXIT_CODES.get(self.signum, 130))
        self.signum = signum
        self.event.set()
        raise Interrupted(signum)

    def check(self) -> None:
        if self.event.is_set():
            raise Interrupted(self.signum or signal.SIGINT)


_stop = _Stop()


@contextmanager
def _signals_stop_the_run():
    previous = {s: signal.signal(s, _stop.handle) for s in EXIT_CODES}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # someone else's process, or no way to ask: leave its files alone
    return True


def _remove_partials(folders, pids: set[int] | None = None) -> int:
    """Remove the temporary files of runs in ``folders``: those of ``pids``, or (None) of every process
    no longer alive (a run killed with SIGKILL). Returns how many were removed."""
    removed = 0
    for folder in folders:
        try:
            entries = list(Path(folder).iterdir())
        except OSError:
            continue
        for entry in entries:
            match = _PARTIAL.match(entry.name)
            if match is None or not entry.is_file():
                continue
            pid = int(match.group(1))
            if (pid in pids) if pids is not None else not _alive(pid):
                entry.unlink(missing_ok=True)
                removed += 1
    return removed


#: BVH (Y up) seen as Blender's BVH importer shows it (Z up): (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


def script_arguments(argv: list[str]) -> list[str]:
    """The batch's own arguments: after ``--`` when Blender runs the script, else after the program."""
    return argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]


@dataclass(frozen=True)
class Options:
    model: str = "eld"
    custom_model_path: str = ""
    strength: float = 1.0
    frame_range: str = "ACTION"  # ACTION, or START-END
    fill_gaps: bool = True
    enforce_bone_lengths: bool = True
    joint_map: str = "AUTO"
    dry_run: bool = False
    plots: bool = False
    threads: int = 0

    def denoise_keywords(self) -> dict:
        start, end = self.custom_range() or (1, 250)
        return dict(
            model=self.model,
            custom_model_path=self.custom_model_path,
            threads=self.threads,
            strength=self.strength,
            frame_range="CUSTOM" if self.custom_range() else "ACTION",
            frame_start=start,
            frame_end=end,
            fill_gaps=self.fill_gaps,
            enforce_bone_lengths=self.enforce_bone_lengths,
            joint_map=self.joint_map,
        )

    def custom_range(self) -> tuple[int, int] | None:
        if self.frame_range == "ACTION":
            return None
        start, end = (int(v) for v in self.frame_range.split("-"))
        if start > end:
            raise ValueError(f"the frame range {self.frame_range} ends before it starts")
        return start, end


def _usage_problem(options: Options, output: Path) -> str | None:
    """What is wrong with the options as a whole (checked once, before any file), or None."""
    from .core.jointmaps import PRESETS
    from .inference import ModelError, load_model

    if options.joint_map != "AUTO" and options.joint_map not in PRESETS:
        return f"unknown --joint-map {options.joint_map!r}; choose AUTO or one of {', '.join(PRESETS)}"
    if output.exists() and not output.is_dir():
        return f"-o {output} is a file, not a folder"
    try:  # loaded once here (and cached for this process): a bad model fails the run, not every file
        load_model(options.custom_model_path or options.model)
    except ModelError as exc:
        return str(exc)
    return None


def _report_path_problem(path: Path) -> str | None:
    """Why the report cannot be written at ``path`` (checked before any work), or None."""
    if path.is_dir():
        return "it is a folder"
    existing = next(parent for parent in path.parents if parent.exists())
    if not existing.is_dir():
        return f"{existing} is a file, not a folder"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.with_name(f".{path.name}.probe-{os.getpid()}")
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _finite(value):
    """The report with NaN and infinite numbers as null: strict JSON that every reader takes."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="eld_blender.batch", description="Denoise every armature's animation in .bvh, .fbx and .blend files."
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="files and folders")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    p.add_argument("--recursive", action="store_true", help="look into sub-folders of folder inputs")
    p.add_argument("--model", default="eld", help="eld (default), eld_paper, or a path to an .onnx model")
    p.add_argument("--strength", type=float, default=1.0, help="0 keeps the original, 1 the cleaned motion")
    p.add_argument("--frame-range", default="ACTION", help="ACTION (default, every keyed frame) or START-END")
    p.add_argument("--no-fill-gaps", dest="fill_gaps", action="store_false", help="refuse missing and NaN keys")
    p.add_argument(
        "--no-bone-lengths", dest="enforce_bone_lengths", action="store_false", help="do not enforce rest lengths"
    )
    p.add_argument("--joint-map", default="AUTO", help="AUTO, cmu_bvh, mixamo, smpl or unreal")
    p.add_argument("--jobs", type=int, default=0, help="files at once, each on one core (default 0: one file per core)")
    p.add_argument("--report", type=Path, help="write the JSON report here")
    p.add_argument("--plots", action="store_true", help="a before/after PNG beside each output")
    p.add_argument("--dry-run", action="store_true", help="analyse only: jitter, gaps and spikes per bone")
    p.add_argument("--skip-existing", action="store_true", help="skip inputs whose output exists (resume)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    return p


def find_inputs(inputs: list[str], recursive: bool, output: Path | None = None) -> list[tuple[Path, Path]]:
    """(path, output path relative to DIR) for every motion file named or inside a named folder;
    files inside ``output`` (an output folder within an input folder) are the run's own, left out."""
    found: list[tuple[Path, Path]] = []
    own = output.resolve() if output is not None else None
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            pattern = "**/*" if recursive else "*"
            for file in sorted(path.glob(pattern)):
                if own is not None and own != path.resolve() and file.resolve().is_relative_to(own):
                    continue
                if file.is_file() and file.suffix.lower() in FORMATS:
                    found.append((file, file.relative_to(path)))
        else:  # a file (or an unreadable path, which fails as one)
            found.append((path, Path(path.name)))
    return found


# --- one file ------------------------------------------------------------------------------------


@contextmanager
def _written_atomically(target: Path):
    """Yields a temporary name beside ``target`` (with its suffix: exporters check it) to write to;
    renamed onto ``target`` when the block succeeds, removed when it does not."""
    partial = target.with_name(f".{target.stem}.partial-{os.getpid()}{target.suffix}")
    _stop.check()  # a stopped run starts no output
    try:
        yield partial
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)


def _plot(target: Path, original_positions, cleaned_positions) -> None:
    """The before/after picture of a cleanup (joint positions, Z up) beside its output."""
    from .core.cleanup import Z_UP_TO_Y_UP
    from .plots import before_after_png

    before, after = original_positions @ Z_UP_TO_Y_UP.T, cleaned_positions @ Z_UP_TO_Y_UP.T
    before_after_png(before, after, target.with_suffix(target.suffix + ".png"))


#: Peak memory of a BVH file's cleanup per byte of the file (benchmarks/batch_memory.py), with a margin
BVH_MEMORY_PER_BYTE = 9


def _available_memory_bytes() -> int | None:
    """Memory the system can give without swapping (Linux's MemAvailable), or None where unknown."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.1f} GB" if n_bytes >= 1e9 else f"{n_bytes / 1e6:.0f} MB"


def _check_memory(path: Path) -> None:
    """Refuse a take whose cleanup would not fit in the free memory, before reading it."""
    needed, available = path.stat().st_size * BVH_MEMORY_PER_BYTE, _available_memory_bytes()
    if available is not None and needed > available:
        raise MemoryError(
            f"{path.name} would need about {_size(needed)} to clean and {_size(available)} are free: "
            "clean it in parts (--frame-range) or on a machine with more memory"
        )


def process_bvh(path: Path, target: Path, options: Options) -> dict:
    from .core.bvh import read_bvh, write_bvh
    from .core.cleanup import CleanupOptions, analyse_take, clean_take
    from .core.geometry import motion_from_pose
    from .core.jointmaps import joint_map_from_names, require_enough_joints
    from .core.skeleton import local_transforms
    from .inference import load_model

    _check_memory(path)
    motion = read_bvh(path)
    skeleton = motion.skeleton
    resolved = joint_map_from_names(skeleton.joint_names, options.joint_map).resolve(skeleton.joint_names)
    require_enough_joints(resolved, path.name)  # the BVH path is pure numpy: no bpy in this process
    frames = options.custom_range()
    first, last = (1, motion.n_frames) if frames is None else frames  # Blender's numbering: file frame 0 is 1
    if not (1 <= first <= last <= motion.n_frames):
        raise ValueError(f"frame range {first}-{last} is outside the take's frames 1-{motion.n_frames}")
    whole = first == 1 and last == motion.n_frames
    part = motion if whole else motion.frames(first - 1, last)
    # float32, as the operator reads Blender's keys: a 100,000-frame take's rotations are 155 MB, not 310
    translations, rotations = local_transforms(part, dtype=np.float32)
    denoiser = load_model(options.custom_model_path or options.model, options.threads)
    if options.dry_run:
        return {"armatures": [path.stem], "fps": motion.fps, **analyse_take(
            skeleton, rotations, translations, resolved, denoiser.body_scale, Y_UP_TO_Z_UP)}  # fmt: skip
    result = clean_take(
        skeleton,
        rotations,
        translations,
        resolved,
        denoiser,
        CleanupOptions(
            strength=options.strength,
            fill_gaps=options.fill_gaps,
            enforce_bone_lengths=options.enforce_bone_lengths,
            threads=options.threads,
        ),
        root_matrix=Y_UP_TO_Z_UP,
        first_frame=first,
        fps=motion.fps,
        progress=lambda _stage: _stop.check(),  # a stopped run leaves a long take between its stages
    )
    del rotations, translations
    # The take was read for this file alone: its channels take the cleaned frames in place.
    motion.channels[first - 1 : last] = motion_from_pose(part, result.rotations, result.translations).channels
    summary = result.summary
    summary.pop("seconds", None)
    plotted = (result.original_positions, result.cleaned_positions) if options.plots else None
    del result, part  # what the cleanup held goes before the output is written
    with _written_atomically(target) as partial:
        write_bvh(motion, partial)
    if plotted is not None:
        _plot(target, *plotted)
    return {"armatures": [path.stem], "fps": motion.fps, **summary}


def _blender_armatures(bpy) -> list:
    """Animated armatures, one per action: an action shared by several armatures is cleaned once."""
    from .blender_io import action_slot_identifier

    seen, out = set(), []
    for o in bpy.context.scene.objects:
        if o.type == "ARMATURE" and o.animation_data is not None and o.animation_data.action is not None:
            action = o.animation_data.action
            key = (action.name, action_slot_identifier(o))
            if key not in seen:
                seen.add(key)
                out.append(o)
    return out


_registered_here = False


def _ensure_registered(bpy) -> None:
    """The add-on's classes and properties, registered by this process when no enabled add-on has."""
    global _registered_here
    if not hasattr(bpy.types.Object, "eld_original_action"):
        from . import register

        register()
        _registered_here = True


def _unregister() -> None:
    """Undo :func:`_ensure_registered` (Blender 4.2's module crashes at exit with them registered)."""
    global _registered_here
    if _registered_here:
        from . import unregister

        unregister()
        _registered_here = False


def process_blender(path: Path, target: Path, options: Options) -> dict:
    import bpy

    from .denoise import analyse_armature, denoise_armature

    suffix = path.suffix.lower()
    if suffix == ".blend":
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    else:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        _ensure_registered(bpy)
        result = bpy.ops.import_scene.fbx(filepath=str(path))
        if result != {"FINISHED"}:
            raise ValueError(f"Blender's FBX importer could not read the file ({result})")
    _ensure_registered(bpy)
    armatures = _blender_armatures(bpy)
    if not armatures:
        raise ValueError("no armature with an action in this file")
    records, results = [], []
    for obj in armatures:
        bpy.context.view_layer.objects.active = obj
        if options.dry_run:
            records.append(analyse_armature(obj, **options.denoise_keywords()))
        else:
            keep = suffix == ".blend"
            records.append(denoise_armature(obj, keep_original=keep, results=results, **options.denoise_keywords()))
    if not options.dry_run:
        with _written_atomically(target) as partial:
            if suffix == ".blend":
                bpy.ops.wm.save_as_mainfile(filepath=str(partial), copy=True, compress=False)
            else:
                bpy.ops.export_scene.fbx(filepath=str(partial), bake_anim=True, add_leaf_bones=False)
        if options.plots:  # the first armature's
            _plot(target, results[0].original_positions, results[0].cleaned_positions)
    return _merge(records, [o.name for o in armatures])


COUNTS = ("frames", "gaps_filled", "spikes_filled", "gaps_found", "spikes_found")
PER_FRAME = ("mean_correction_cm", "bone_length_error_before_cm", "bone_length_error_after_cm")


def _aggregate(records: list[dict]) -> dict:
    """Counts summed, per-frame means weighted by frames, the largest correction: over ``records``."""
    out = {}
    for key in COUNTS:
        if any(key in r for r in records):
            out[key] = int(sum(r.get(key, 0) for r in records))
    weights = [r.get("frames", 0) for r in records]
    for key in PER_FRAME:
        if records and all(key in r for r in records) and sum(weights):
            out[key] = float(np.average([r[key] for r in records], weights=weights))
    if any("max_correction_cm" in r for r in records):
        out["max_correction_cm"] = float(max(r.get("max_correction_cm", 0.0) for r in records))
    return out


def _merge(records: list[dict], names: list[str]) -> dict:
    """One record for a file from its armatures' summaries."""
    out = {"armatures": names, "per_armature": records}
    first = records[0]
    for key in ("fps", "frame_step", "jitter_cm", "jitter_share", "joints_mapped", "read_path"):
        if key in first:
            out[key] = first[key]
    out.update(_aggregate(records))
    if "joints" in first:
        per_name = {n: r["joints"] for n, r in zip(names, records, strict=True)}
        out["joints"] = first["joints"] if len(records) == 1 else per_name
    return out


#: A report's failure message and traceback are cut to these lengths (a hostile file's token may be megabytes)
MAX_MESSAGE, MAX_TRACEBACK = 300, 3000


def _failure_message(path: Path, exc: Exception) -> str:
    """``Type: message`` naming the file, at most MAX_MESSAGE characters."""
    message = str(exc).strip()
    if not message.startswith(str(path)):
        message = f"{path.name}: {message}"
    message = f"{type(exc).__name__}: {message}"
    return message if len(message) <= MAX_MESSAGE else message[: MAX_MESSAGE - 3] + "..."


def process_file(path: Path, target: Path, options: Options, skip_existing: bool = False) -> dict:
    """One input -> its output and its report record; never raises."""
    started = time.perf_counter()
    if _in_worker and os.environ.get("ELD_BATCH_CRASH_ON") == path.name:  # tests: a worker's hard crash
        os.abort()
    record = {"path": str(path), "output": None if options.dry_run else str(target), "status": "ok", "error": None}
    try:
        if not options.dry_run and skip_existing and target.exists():
            record.update(status="skipped", error="output exists", seconds=0.0)
            return record
        if not path.is_file():
            raise FileNotFoundError(f"cannot read {path}: no such file")
        if not os.access(path, os.R_OK):
            raise PermissionError(f"cannot read {path}: permission denied")
        suffix = path.suffix.lower()
        if suffix not in FORMATS:
            raise ValueError(f"unsupported file type {suffix!r} (use .bvh, .fbx or .blend)")
        if not options.dry_run:
            target.parent.mkdir(parents=True, exist_ok=True)
        details = process_bvh(path, target, options) if suffix == ".bvh" else process_blender(path, target, options)
        details.pop("timings", None)
        record.update(details)
    except Exception as exc:  # one file's failure is reported and the run goes on
        record.update(status="failed", error=_failure_message(path, exc))
        record["traceback"] = traceback.format_exc(limit=6)[-MAX_TRACEBACK:]
    record["seconds"] = round(time.perf_counter() - started, 4)
    return record


# --- the run -------------------------------------------------------------------------------------


class Progress:
    def __init__(self, total: int, quiet: bool):
        self.total, self.quiet, self.done, self.started = total, quiet, 0, time.perf_counter()
        self.counts = {"ok": 0, "failed": 0, "skipped": 0}

    def update(self, record: dict) -> None:
        self.done += 1
        self.counts[record["status"]] += 1
        if self.quiet:
            return
        elapsed = time.perf_counter() - self.started
        left = elapsed / self.done * (self.total - self.done)
        message = f" ({record['error']})" if record["error"] else ""
        print(
            f"[{self.done}/{self.total}] {record['status']:7s} {record['path']} {record['seconds']:.2f} s{message} | "
            f"ok {self.counts['ok']}, failed {self.counts['failed']}, skipped {self.counts['skipped']}, "
            f"about {left:.0f} s left",
            file=sys.stderr,
            flush=True,
        )


def _worker_command(options: Options) -> list[str]:
    """A worker of the same form as this run: ``blender -b ... --python batch.py`` or ``python -m``."""
    # A real Blender has bpy loaded before it runs this script. Importing the bpy module only to
    # find out costs the run most of a second before its first worker starts.
    bpy = sys.modules.get("bpy")
    binary = bpy.app.binary_path if bpy is not None else ""
    payload = json.dumps(asdict(options))
    if binary:
        script = str(Path(__file__).resolve())
        return [binary, "-b", "--factory-startup", "--python-exit-code", "1", "--python", script, "--",
                "--worker", "-o", "-", payload]  # fmt: skip
    return [sys.executable, "-m", "eld_blender.batch", "--worker", "-o", "-", payload]


def _run_here(tasks: list[tuple[Path, Path]], options: Options, skip: bool, progress, results: dict[int, dict]) -> None:
    """Every file in this process, one after another, into ``results`` (by task index)."""
    try:
        for index, (path, target) in enumerate(tasks):
            _stop.check()
            results[index] = process_file(path, target, options, skip)
            progress.update(results[index])
    finally:
        _unregister()


def _run_workers(
    tasks: list[tuple[Path, Path]], options: Options, jobs: int, skip: bool, progress, results: dict[int, dict]
) -> None:
    """Files handed out one at a time to ``jobs - 1`` worker processes and to this process itself,
    which takes BVH files only (their path is pure numpy, safe in a thread beside the pipes) and so
    needs no start-up of its own; once it has none left to take (at once, for a library of .fbx and
    .blend files or with --plots), one more worker takes its place. A dead worker's file fails and
    a new worker starts. Records go into ``results`` (by task index) as files finish; once the run is
    stopped no file is handed out, and the workers are stopped with it."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    # Each file keeps to its share of the cores: numpy's BLAS too, no oversubscription.
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = str(options.threads)
    command = _worker_command(options)

    def size(task) -> int:
        try:
            return task[1][0].stat().st_size
        except OSError:
            return 0

    pending = sorted(enumerate(tasks), key=size, reverse=True)  # longest first: the workers end together
    selector = selectors.DefaultSelector()
    lock = threading.Lock()

    def take(local: bool):
        with lock:
            if _stop.event.is_set():
                return None
            for i, (_index, task) in enumerate(pending):
                if not local or (task[0].suffix.lower() == ".bvh" and not options.plots):
                    return pending.pop(i)
        return None

    wake_read, wake_write = os.pipe()  # the local lane says here that it is done
    selector.register(wake_read, selectors.EVENT_READ, None)

    def local_worker():
        try:
            while (picked := take(local=True)) is not None:
                index, (path, target) = picked
                record = process_file(path, target, options, skip)
                with lock:
                    results[index] = record
                    progress.update(record)
        except Interrupted:  # the run was stopped: the file in hand is left unfinished
            pass
        finally:
            os.write(wake_write, b"!")

    def start():
        proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        _stop.children.append(proc)
        state = {"proc": proc, "task": None, "buffer": b""}
        selector.register(proc.stdout.fileno(), selectors.EVENT_READ, state)
        feed(state)

    def feed(state):
        picked = take(local=False)
        if picked is not None:
            index, (path, target) = picked
            state["task"] = index
            task = json.dumps({"path": str(path), "target": str(target), "skip": skip}) + "\n"
            try:
                state["proc"].stdin.write(task.encode())
                state["proc"].stdin.flush()
            except OSError:  # the worker died: its stdout ends next and the task is reported failed
                pass
        else:
            state["task"] = None
            try:
                state["proc"].stdin.close()
            except OSError:
                pass

    def finished(state, record):
        with lock:
            results[state["task"]] = record
            progress.update(record)

    here = threading.Thread(target=local_worker, name="eld-batch-local", daemon=True)
    try:
        for _ in range(min(jobs - 1, len(tasks))):
            start()
        here.start()
        _serve(selector, wake_read, wake_write, lock, pending, tasks, start, feed, finished)
        here.join()
    finally:
        if _stop.event.is_set():
            _stop_children()
            for key in list(selector.get_map().values()):  # records the workers wrote before they stopped
                if key.data is not None:
                    _drain(key.fd, key.data, finished)


def _records_in(lines: list[bytes]) -> list[dict]:
    """The records among a worker's output lines (Blender's own messages go to stdout too, and may
    leave a line unfinished before a record); a record cut short by a signal is dropped."""
    records = []
    for line in lines:
        text = line.decode(errors="replace")
        at = text.find(RECORD_PREFIX)
        if at >= 0:
            try:
                records.append(json.loads(text[at + len(RECORD_PREFIX) :]))
            except json.JSONDecodeError:
                pass
    return records


def _drain(fd: int, state: dict, finished) -> None:
    """Read what an ended worker left in its pipe, and take the records in it."""
    data = state["buffer"]
    try:
        while chunk := os.read(fd, 65536):
            data += chunk
    except OSError:
        pass
    for record in _records_in(data.split(b"\n")):
        finished(state, record)


def _stop_children(grace_s: float = 3.0) -> None:
    """Ask every worker to stop (each removes its own temporary file), then kill those still running."""
    for proc in _stop.children:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for proc in _stop.children:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _serve(selector, wake_read, wake_write, lock, pending, tasks, start, feed, finished) -> None:
    """The pool's loop: hand out files as workers report, replace dead workers, until all have ended."""
    while selector.get_map():
        for key, _ in selector.select():
            if key.fd == wake_read:  # this process has no file left it may take: a worker takes its lane
                selector.unregister(wake_read)
                os.close(wake_read)
                os.close(wake_write)
                with lock:
                    more = bool(pending)
                if more:
                    start()
                continue
            state = key.data
            chunk = os.read(key.fd, 65536)  # raw reads: a buffered readline would hide lines from select()
            if chunk:
                state["buffer"] += chunk
                *lines, state["buffer"] = state["buffer"].split(b"\n")
                for record in _records_in(lines):
                    finished(state, record)
                    feed(state)
                continue
            selector.unregister(key.fd)  # the worker ended
            code = state["proc"].wait()
            _stop.check()  # the run is stopping (the workers got the Ctrl-C too): its file is unfinished, not failed
            if state["task"] is not None:  # it died on a file
                path, _target = tasks[state["task"]]
                finished(state, {"path": str(path), "output": None, "status": "failed", "seconds": 0.0,
                                 "error": f"the worker process crashed on this file (exit code {code})"})  # fmt: skip
                if pending:
                    start()


_in_worker = False


def worker(options: Options) -> int:
    """Read tasks (JSON lines) from stdin, write one record line per task to stdout. A signal, or the
    run that started it going away, stops it at once (its temporary file removed), without a traceback."""
    global _in_worker
    _in_worker = True
    parent = os.getppid()
    threading.Thread(target=_stop_when_orphaned, args=(parent,), name="eld-batch-orphan", daemon=True).start()
    try:
        with _signals_stop_the_run():
            for line in sys.stdin:
                task = json.loads(line)
                record = process_file(Path(task["path"]), Path(task["target"]), options, task["skip"])
                sys.stdout.write(RECORD_PREFIX + json.dumps(record) + "\n")
                sys.stdout.flush()
    except Interrupted as stop:
        return EXIT_CODES.get(stop.signum, 130)
    except BrokenPipeError:  # the run is gone: nobody reads the record
        return EXIT_CODES[signal.SIGTERM]
    finally:
        _unregister()
    return 0


def _stop_when_orphaned(parent: int, every_s: float = 0.5) -> None:
    """A worker whose run was killed (SIGKILL: it could not stop its workers) stops itself."""
    while True:
        time.sleep(every_s)
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGTERM)
            return


def totals(records: list[dict]) -> dict:
    out = {"files": len(records)}
    for status in ("ok", "failed", "skipped", "interrupted"):
        out[status] = sum(r["status"] == status for r in records)
    out["frames"] = 0
    out.update(_aggregate([r for r in records if r["status"] == "ok"]))
    out["seconds"] = round(sum(r["seconds"] for r in records), 3)
    return out


#: --jobs is capped at this many processes per core: past it they only queue for the cores and hold memory
MOST_JOBS_PER_CORE = 2


def plan_jobs(requested: int, n_files: int, cores: int) -> tuple[int, int]:
    """(files at once, threads per file) for ``--jobs requested`` (0: one file per core); never more
    processes than files."""
    if requested:
        return max(1, min(requested, n_files, MOST_JOBS_PER_CORE * cores)), 1
    jobs = max(1, min(cores, n_files))
    return jobs, max(1, cores // jobs)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    custom_model = args.model if args.model not in ("eld", "eld_paper") else ""
    if args.worker:
        return worker(Options(**json.loads(args.inputs[0])))
    if args.jobs < 0:
        parser().error("--jobs must be 0 (one file per core) or more")
    if not 0.0 <= args.strength <= 1.0:
        parser().error("--strength must be between 0 and 1")
    options = Options(
        model="CUSTOM" if custom_model else args.model,
        custom_model_path=os.path.abspath(custom_model) if custom_model else "",
        strength=args.strength,
        frame_range=args.frame_range,
        fill_gaps=args.fill_gaps,
        enforce_bone_lengths=args.enforce_bone_lengths,
        joint_map=args.joint_map,
        dry_run=args.dry_run,
        plots=args.plots,
    )
    try:
        options.custom_range()
    except ValueError as exc:
        parser().error(f"--frame-range must be ACTION or START-END with START <= END, not {args.frame_range!r} ({exc})")
    problem = _usage_problem(options, Path(args.output))
    if problem:
        parser().error(problem)
    tasks = [
        (path, Path(args.output) / relative)
        for path, relative in find_inputs(args.inputs, args.recursive, Path(args.output))
    ]
    if not tasks:
        parser().error("no .bvh, .fbx or .blend files found in the inputs")
    inputs = {path.resolve() for path, _ in tasks if path.exists()}
    targets: dict[Path, Path] = {}
    for path, target in tasks:  # inputs are never written, and no two inputs write one output
        resolved = target.resolve()
        if resolved in inputs and not args.dry_run:
            parser().error(f"the output {target} would overwrite the input {path}; choose another -o")
        if resolved in targets:
            parser().error(f"{targets[resolved]} and {path} would both be written to {target}")
        targets[resolved] = path
    if args.report:
        problem = _report_path_problem(args.report)
        if problem:
            parser().error(f"cannot write the report to {args.report}: {problem}")
    jobs, threads = plan_jobs(args.jobs, len(tasks), os.cpu_count() or 1)
    options = replace(options, threads=threads)
    folders = {target.parent for _, target in tasks} | ({args.report.parent} if args.report else set())
    _remove_partials(folders)  # what a killed run left behind
    progress = Progress(len(tasks), args.quiet)
    results: dict[int, dict] = {}
    stopped = None
    with _signals_stop_the_run():
        try:
            if jobs == 1:
                _run_here(tasks, options, args.skip_existing, progress, results)
            else:
                _run_workers(tasks, options, jobs, args.skip_existing, progress, results)
        except Interrupted as stop:
            stopped = stop.signum
            _remove_partials(folders, {os.getpid(), *(proc.pid for proc in _stop.children)})
    records = [results.get(i) or _interrupted_record(path) for i, (path, _target) in enumerate(tasks)]
    report = {"files": records, "totals": totals(records), "options": asdict(options)}
    if args.report:
        partial = args.report.with_name(f".{args.report.name}.partial-{os.getpid()}")
        partial.write_text(json.dumps(_finite(report), indent=1, allow_nan=False))
        os.replace(partial, args.report)
    t = report["totals"]
    if not args.quiet or stopped is not None:
        word = "interrupted" if stopped is not None else "done"
        summary = f"{word}: {t['ok']} ok, {t['failed']} failed, {t['skipped']} skipped, {t['frames']} frames"
        print(summary + (f", {t['interrupted']} not finished" if stopped is not None else ""), file=sys.stderr)
    if stopped is not None:  # the local lane may hold an unfinished file: nothing of this run goes on
        sys.stderr.flush()
        os._exit(EXIT_CODES.get(stopped, 130))
    return 1 if t["failed"] else 0


def _interrupted_record(path: Path) -> dict:
    return {"path": str(path), "output": None, "status": "interrupted", "error": "the run was stopped", "seconds": 0.0}


if __name__ == "__main__":
    sys.exit(main())
