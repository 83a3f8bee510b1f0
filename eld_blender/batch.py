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
  operator's own steps (``steps.clean``) with the rig seen Z up as Blender's importer shows it.
* .fbx: Blender's FBX importer, the operator's own ``denoise.denoise_armature`` on every
  animated armature, Blender's FBX exporter with the animation curves from numpy (``fbx_io``;
  the report's ``fbx_written_by`` says where Blender's own frame-by-frame bake wrote them instead).
* .blend: opened, every animated armature cleaned by ``denoise.denoise_armature`` (the original action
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
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .core.detect import fault_words
from .core.options import SHIPPED_MODELS, DenoiseOptions, OptionError, flag_fields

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
    """A run's options: the denoise options (``core.options``, whose fields give the flags) and the batch's own."""

    denoise: DenoiseOptions = field(default_factory=DenoiseOptions)
    dry_run: bool = False
    plots: bool = False

    @classmethod
    def from_dict(cls, values: dict) -> Options:
        return cls(DenoiseOptions(**values["denoise"]), values["dry_run"], values["plots"])


def denoise_options_from(args: argparse.Namespace) -> DenoiseOptions:
    """The denoise options of the parsed flags: a model that is not a shipped name is a file, and
    ``--frame-range START-END`` a custom range (OptionError says what is wrong)."""
    from .core.jointmaps import PRESETS

    values = {f.name: getattr(args, f.name) for f in flag_fields()}
    for f in flag_fields():
        if "turns_on" in f.metadata:
            if values[f.name] is None:
                del values[f.name]
            else:
                values[f.metadata["turns_on"]] = True
    if values["joint_map"] != "AUTO" and values["joint_map"] not in PRESETS:  # a batch has no stored map
        raise OptionError(f"unknown --joint-map {values['joint_map']!r}; choose AUTO or one of {', '.join(PRESETS)}")
    if values["model"] not in SHIPPED_MODELS:
        values.update(model="CUSTOM", custom_model_path=os.path.abspath(values["model"]))
    if values["frame_range"] != "ACTION":
        try:
            start, end = (int(v) for v in values["frame_range"].split("-"))
        except ValueError:
            raise OptionError(
                f"--frame-range must be ACTION or START-END with START <= END, not {values['frame_range']!r}"
            ) from None
        values.update(frame_range="CUSTOM", frame_start=start, frame_end=end)
    return DenoiseOptions(**values)


def _usage_problem(options: Options, output: Path) -> str | None:
    """What is wrong with the options as a whole (checked once, before any file), or None."""
    from .inference import ModelError, load_model

    if output.exists() and not output.is_dir():
        return f"-o {output} is a file, not a folder"
    try:  # loaded once here (and cached for this process): a bad model fails the run, not every file
        load_model(options.denoise.model_file)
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
    for f in flag_fields():  # the denoise options, as core.options defines them
        meta = f.metadata
        if isinstance(f.default, bool):
            p.add_argument(meta["flag"], dest=f.name, action="store_false" if f.default else "store_true",
                           help=meta["help"])  # fmt: skip
        elif "turns_on" in meta:  # given: its switch is on too; not given: the switch stays off
            p.add_argument(meta["flag"], dest=f.name, type=type(f.default), default=None, metavar=meta["metavar"],
                           help=meta["help"])  # fmt: skip
        else:
            p.add_argument(meta["flag"], dest=f.name, type=type(f.default), default=f.default, help=meta["help"])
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


def _plot(target: Path, original_positions, cleaned_positions, fps: float) -> None:
    """The before/after picture of a cleanup (joint positions, Z up) beside its output."""
    from .core.cleanup import Z_UP_TO_Y_UP
    from .plots import before_after_png

    before, after = original_positions @ Z_UP_TO_Y_UP.T, cleaned_positions @ Z_UP_TO_Y_UP.T
    before_after_png(before, after, target.with_suffix(target.suffix + ".png"), fps)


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
    """A BVH file through the cleanup without Blender: its own reader and writer, the shared steps."""
    from .core.bvh import read_bvh, write_bvh
    from .core.geometry import motion_from_pose
    from .core.jointmaps import joint_map_from_names
    from .core.skeleton import local_transforms
    from .steps import TakeToClean, analyse, clean, resolve_joints

    _check_memory(path)
    motion = read_bvh(path)
    names = motion.skeleton.joint_names
    parents = {name: names[p] if p >= 0 else None for name, p in zip(names, motion.skeleton.parents, strict=True)}
    chosen = options.denoise.joint_map
    resolved = resolve_joints(joint_map_from_names(names, chosen, parents), names, path.name, chosen == "AUTO")
    first, last = options.denoise.custom_range or (1, motion.n_frames)  # Blender's numbering: file frame 0 is 1
    if not (1 <= first <= last <= motion.n_frames):
        raise ValueError(f"frame range {first}-{last} is outside the take's frames 1-{motion.n_frames}")
    part = motion if (first, last) == (1, motion.n_frames) else motion.frames(first - 1, last)
    # float32, as the operator reads Blender's keys: half the memory of a long take
    translations, rotations = local_transforms(part, dtype=np.float32)
    take = TakeToClean(path.stem, motion.skeleton, rotations, translations, motion.fps, first, Y_UP_TO_Z_UP)
    del rotations, translations
    if options.dry_run:
        return {"armatures": [path.stem], **analyse(take, resolved, options.denoise)}
    # a stopped run leaves a long take between its stages
    result = clean(take, resolved, options.denoise, progress=lambda _stage: _stop.check())
    del take
    # The take was read for this file alone: its channels take the cleaned frames in place.
    motion.channels[first - 1 : last] = motion_from_pose(part, result.rotations, result.translations).channels
    summary = result.summary
    summary.pop("seconds", None)
    plotted = (result.original_positions, result.cleaned_positions, summary["fps"]) if options.plots else None
    del result, part  # what the cleanup held goes before the output is written
    with _written_atomically(target) as partial:
        write_bvh(motion, partial)
    if plotted is not None:
        _plot(target, *plotted)
    if options.denoise.reduce_keys:
        summary["reduce_keys"] = "not applied: a BVH file stores every frame"
    return {"armatures": [path.stem], **summary}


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
    """An .fbx or .blend file: every animated armature through the operator's ``denoise_armature``."""
    import bpy

    from . import blender_io, fbx_io
    from .denoise import analyse_armature, denoise_armature

    suffix = path.suffix.lower()
    if suffix == ".blend":
        blender_io.open_blend(path)
    else:
        blender_io.open_empty()
        _ensure_registered(bpy)
        blender_io.import_fbx(path)
    _ensure_registered(bpy)
    armatures = blender_io.animated_armatures()
    if not armatures:
        raise ValueError("no armature with an action in this file")
    records, results = [], []
    for obj in armatures:
        blender_io.make_active(obj)
        if options.dry_run:
            records.append(analyse_armature(obj, options.denoise))
        else:  # an FBX is written without the kept original; a .blend keeps it
            denoise = replace(options.denoise, keep_original=suffix == ".blend")
            records.append(denoise_armature(obj, denoise, results=results))
            if denoise.reduce_keys and suffix == ".fbx":
                records[-1]["reduce_keys"] = "reduced in Blender; the FBX file keys every frame again"
    if not options.dry_run:
        with _written_atomically(target) as partial:
            if suffix == ".blend":
                blender_io.save_blend_copy(partial)
            else:
                written = fbx_io.export_fbx(partial)
        if options.plots:  # the first armature's
            _plot(target, results[0].original_positions, results[0].cleaned_positions, records[0]["fps"])
    merged = _merge(records, [o.name for o in armatures])
    if not options.dry_run and suffix == ".fbx":
        merged["fbx_written_by"] = written
    return merged


COUNTS = ("frames", "gaps_filled", "spikes_filled", "gaps_found", "spikes_found", "fault_frames_repaired")
PER_FRAME = ("mean_correction_cm", "bone_length_error_before_cm", "bone_length_error_after_cm")
FOOT_KEYS = ("foot_contact_frames", "foot_skate_before_cm", "foot_skate_after_cm")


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
    found = [r["faults_found"] for r in records if r.get("faults_found")]
    if found:  # per kind, summed
        out["faults_found"] = {kind: int(sum(f.get(kind, 0) for f in found)) for kind in found[0]}
    return out


def _merge(records: list[dict], names: list[str]) -> dict:
    """One record for a file from its armatures' summaries."""
    out = {"armatures": names, "per_armature": records}
    first = records[0]
    for key in ("fps", "frame_step", "jitter_cm", "jitter_share", "joints_mapped", "read_path"):
        if key in first:
            out[key] = first[key]
    out.update(_aggregate(records))
    if len(records) == 1:  # foot contacts belong to one body
        out.update({k: first[k] for k in FOOT_KEYS if k in first})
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
        faults = fault_words(record, "found" if record.get("output") is None else "repaired")
        message += f", {faults}" if faults else ""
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


class WorkerPool:
    """Files handed out one at a time to ``jobs - 1`` worker processes and to this process itself,
    which takes BVH files only (their path is pure numpy, safe in a thread beside the pipes) and so
    needs no start-up of its own; once it has none left to take (at once, for a library of .fbx and
    .blend files or with --plots), one more worker takes its place. A dead worker's file fails and
    a new worker starts. Records go into ``results`` (by task index) as files finish; once the run is
    stopped no file is handed out, and the workers are stopped with it."""

    def __init__(self, tasks: list[tuple[Path, Path]], options: Options, skip: bool, progress, results: dict):
        self.tasks, self.options, self.skip, self.progress, self.results = tasks, options, skip, progress, results
        self.env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])
        self.env["PYTHONPATH"] = root + (os.pathsep + self.env["PYTHONPATH"] if self.env.get("PYTHONPATH") else "")
        # Each file keeps to its share of the cores: numpy's BLAS too, no oversubscription.
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            self.env[name] = str(options.denoise.threads)
        self.command = _worker_command(options)
        self.pending = sorted(enumerate(tasks), key=self._size, reverse=True)  # longest first: all end together
        self.selector = selectors.DefaultSelector()
        self.lock = threading.Lock()
        self.wake_read, self.wake_write = os.pipe()  # the local lane says here that it is done
        self.selector.register(self.wake_read, selectors.EVENT_READ, None)

    @staticmethod
    def _size(indexed_task) -> int:
        try:
            return indexed_task[1][0].stat().st_size
        except OSError:
            return 0

    def run(self, jobs: int) -> None:
        here = threading.Thread(target=self._local_lane, name="eld-batch-local", daemon=True)
        try:
            for _ in range(min(jobs - 1, len(self.tasks))):
                self.start()
            here.start()
            self._serve()
            here.join()
        finally:
            if _stop.event.is_set():
                _stop_children()
                for key in list(self.selector.get_map().values()):  # records written before they stopped
                    if key.data is not None:
                        _drain(key.fd, key.data, self.finished)

    def take(self, local: bool):
        """The next (index, task) for the local lane (BVH files only) or a worker; None when none is left."""
        with self.lock:
            if _stop.event.is_set():
                return None
            for i, (_index, task) in enumerate(self.pending):
                if not local or (task[0].suffix.lower() == ".bvh" and not self.options.plots):
                    return self.pending.pop(i)
        return None

    def _local_lane(self) -> None:
        try:
            while (picked := self.take(local=True)) is not None:
                index, (path, target) = picked
                record = process_file(path, target, self.options, self.skip)
                with self.lock:
                    self.results[index] = record
                    self.progress.update(record)
        except Interrupted:  # the run was stopped: the file in hand is left unfinished
            pass
        finally:
            os.write(self.wake_write, b"!")

    def start(self) -> None:
        proc = subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=self.env)
        _stop.children.append(proc)
        state = {"proc": proc, "task": None, "buffer": b""}
        self.selector.register(proc.stdout.fileno(), selectors.EVENT_READ, state)
        self.feed(state)

    def feed(self, state: dict) -> None:
        """Give a worker its next file, or close its input when none is left."""
        picked = self.take(local=False)
        state["task"] = None if picked is None else picked[0]
        try:
            if picked is None:
                state["proc"].stdin.close()
                return
            _index, (path, target) = picked
            task = json.dumps({"path": str(path), "target": str(target), "skip": self.skip}) + "\n"
            state["proc"].stdin.write(task.encode())
            state["proc"].stdin.flush()
        except OSError:  # the worker died: its stdout ends next and the task is reported failed
            pass

    def finished(self, state: dict, record: dict) -> None:
        with self.lock:
            self.results[state["task"]] = record
            self.progress.update(record)

    def any_pending(self) -> bool:
        with self.lock:
            return bool(self.pending)

    def _serve(self) -> None:
        """The pool's loop: hand out files as workers report, replace dead workers, until all have ended."""
        while self.selector.get_map():
            for key, _ in self.selector.select():
                if key.fd == self.wake_read:
                    self._local_lane_done()
                elif not self._read_worker(key):
                    self._worker_ended(key)

    def _local_lane_done(self) -> None:
        """This process has no file left it may take: a worker takes its lane."""
        self.selector.unregister(self.wake_read)
        os.close(self.wake_read)
        os.close(self.wake_write)
        if self.any_pending():
            self.start()

    def _read_worker(self, key) -> bool:
        """Take a worker's records and feed it again; False when its output has ended."""
        state = key.data
        chunk = os.read(key.fd, 65536)  # raw reads: a buffered readline would hide lines from select()
        if not chunk:
            return False
        state["buffer"] += chunk
        *lines, state["buffer"] = state["buffer"].split(b"\n")
        for record in _records_in(lines):
            self.finished(state, record)
            self.feed(state)
        return True

    def _worker_ended(self, key) -> None:
        state = key.data
        self.selector.unregister(key.fd)
        code = state["proc"].wait()
        _stop.check()  # the run is stopping (the workers got the Ctrl-C too): its file is unfinished, not failed
        if state["task"] is not None:  # it died on a file
            path, _target = self.tasks[state["task"]]
            error = f"the worker process crashed on this file (exit code {code})"
            self.finished(
                state, {"path": str(path), "output": None, "status": "failed", "seconds": 0.0, "error": error}
            )
            if self.any_pending():
                self.start()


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


_in_worker = False


def child_process(options: Options) -> int:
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


def _checked_run(args: argparse.Namespace) -> tuple[Options, list[tuple[Path, Path]]]:
    """The options and (input, output) tasks of a run, every usage error found before any file."""
    if args.jobs < 0:
        parser().error("--jobs must be 0 (one file per core) or more")
    try:
        options = Options(denoise_options_from(args), dry_run=args.dry_run, plots=args.plots)
    except OptionError as exc:
        parser().error(str(exc))
    problem = _usage_problem(options, Path(args.output))
    if problem:
        parser().error(problem)
    output = Path(args.output)
    tasks = [(path, output / relative) for path, relative in find_inputs(args.inputs, args.recursive, output)]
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
    return options, tasks


def _finish(args, options: Options, tasks, results: dict[int, dict], stopped: int | None) -> int:
    """The report (written atomically), the last line on stderr, and the exit code."""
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
        faults = fault_words(t, "found" if options.dry_run else "repaired")
        summary += f", {faults}" if faults else ""
        print(summary + (f", {t['interrupted']} not finished" if stopped is not None else ""), file=sys.stderr)
    if stopped is not None:  # the local lane may hold an unfinished file: nothing of this run goes on
        sys.stderr.flush()
        os._exit(EXIT_CODES.get(stopped, 130))
    return 1 if t["failed"] else 0


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.worker:
        return child_process(Options.from_dict(json.loads(args.inputs[0])))
    options, tasks = _checked_run(args)
    jobs, threads = plan_jobs(args.jobs, len(tasks), os.cpu_count() or 1)
    options = replace(options, denoise=replace(options.denoise, threads=threads))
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
                WorkerPool(tasks, options, args.skip_existing, progress, results).run(jobs)
        except Interrupted as stop:
            stopped = stop.signum
            _remove_partials(folders, {os.getpid(), *(proc.pid for proc in _stop.children)})
    return _finish(args, options, tasks, results, stopped)


def _interrupted_record(path: Path) -> dict:
    return {"path": str(path), "output": None, "status": "interrupted", "error": "the run was stopped", "seconds": 0.0}


if __name__ == "__main__":
    sys.exit(main())
