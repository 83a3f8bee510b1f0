"""Batch throughput: 20 real CMU takes with ``--jobs 1`` and ``--jobs 2`` in the same run.

``--jobs 1`` cleans one file at a time on one core, ``--jobs 2`` two files at once, one core each
(the default on this 2-core machine), so the speed-up is how well whole files scale over processes.

Prints files per minute for each and the speed-up; last line: one JSON object with ``speedup``.
The two are run in turn ``--repeat`` times and each is timed by its fastest run, as ``timeit``
does: on a shared machine the slower runs measure the neighbours, not the batch.

    .venv/bin/python -m benchmarks.batch [--takes 20] [--repeat 5]
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "cmu"


def library(folder: Path, count: int) -> int:
    """The first ``count`` takes of the data, every subject, as plain .bvh files; returns total frames."""
    from eld_blender.core.bvh import read_bvh

    names = sorted(p.name for p in DATA.iterdir() if p.name.endswith((".bvh", ".bvh.gz")))
    step = max(1, len(names) // count)
    frames = 0
    for name in names[::step][:count]:
        target = folder / name.removesuffix(".gz")
        if name.endswith(".gz"):
            with gzip.open(DATA / name, "rb") as fin:
                target.write_bytes(fin.read())
        else:
            shutil.copy(DATA / name, target)
        frames += read_bvh(target).n_frames
    return frames


def run(folder: Path, out: Path, jobs: int) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "eld_blender.batch", str(folder), "-o", str(out), "--jobs", str(jobs), "--quiet",
         "--report", str(out / "report.json")],
        cwd=REPO, check=True,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    report = json.loads((out / "report.json").read_text())
    assert report["totals"]["failed"] == 0, report["totals"]
    return seconds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--takes", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="eld_batch_bench_"))
    times: dict[int, list[float]] = {1: [], 2: []}
    try:
        (work / "in").mkdir()
        frames = library(work / "in", args.takes)
        for attempt in range(args.repeat):
            for jobs in (1, 2):
                out = work / f"out{jobs}_{attempt}"
                times[jobs].append(run(work / "in", out, jobs))
                shutil.rmtree(out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    one, two = min(times[1]), min(times[2])
    print(f"{args.takes} takes, {frames} frames, fastest of {args.repeat} runs each")
    for jobs in (1, 2):
        print(f"  --jobs {jobs} runs: " + ", ".join(f"{t:.2f}" for t in times[jobs]) + " s")
    print(f"  --jobs 1: {one:6.1f} s, {args.takes / one * 60:6.1f} files/min")
    print(f"  --jobs 2: {two:6.1f} s, {args.takes / two * 60:6.1f} files/min")
    print(f"  speed-up: {one / two:.2f}x")
    median = statistics.median(times[1]) / statistics.median(times[2])
    print(f"  speed-up of the medians: {median:.2f}x")
    print(json.dumps(dict(takes=args.takes, frames=frames, repeat=args.repeat, jobs1_s=one, jobs2_s=two,
                          speedup=one / two, median_speedup=median)))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
