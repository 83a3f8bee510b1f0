"""Memory of the batch on long BVH takes: peak resident growth at 100,000 and 300,000 frames.

Each take (real CMU takes joined end to end) goes through ``python -m eld_blender.batch`` in a
process of its own; its peak resident size (the kernel's ``ru_maxrss``) is measured over that of
the same command on the bundled 142-frame take, run in the same session, so what is printed is
what the take's length adds. Targets: under 1 GB at 100,000 frames and growth linear in frames
(300,000 under 3 GB). Last line: one JSON object.

    .venv/bin/python -m benchmarks.batch_memory [--frames 100000,300000]
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.speed import joined_take
from eld_blender.core.bvh import write_bvh

REPO = Path(__file__).resolve().parents[1]
PEAK = "import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); "
PEAK += "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"


def peak_mb(take: Path, out: Path) -> tuple[float, float]:
    """(peak resident MB, seconds) of the batch cleaning ``take`` alone."""
    shutil.rmtree(out, ignore_errors=True)
    command = [sys.executable, "-m", "eld_blender.batch", str(take), "-o", str(out), "--quiet"]
    started = time.perf_counter()
    run = subprocess.run([sys.executable, "-c", PEAK, *command], cwd=REPO, capture_output=True, text=True, check=True)
    return int(run.stdout.split()[-1]) / 1024, time.perf_counter() - started  # ru_maxrss is in kB on Linux


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", default="100000,300000")
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="eld_batch_memory_"))
    try:
        tiny = work / "tiny.bvh"
        with gzip.open(REPO / "tests" / "data" / "09_06.bvh.gz", "rb") as handle:
            tiny.write_bytes(handle.read())
        baseline, _ = peak_mb(tiny, work / "out")
        print(f"baseline (the 142-frame take): peak resident {baseline:.0f} MB")
        record = {"baseline_mb": baseline, "takes": []}
        for n_frames in (int(f) for f in args.frames.split(",")):
            take = work / f"joined_{n_frames}.bvh"
            write_bvh(joined_take(n_frames), take)
            peak, seconds = peak_mb(take, work / "out")
            growth = peak - baseline
            per_1000 = growth / n_frames * 1000
            print(f"{n_frames:7d} frames ({take.stat().st_size / 1e6:.0f} MB file): peak resident {peak:.0f} MB, "
                  f"growth {growth:.0f} MB ({per_1000:.2f} MB per 1,000 frames), {seconds:.1f} s")  # fmt: skip
            record["takes"].append({"frames": n_frames, "peak_mb": peak, "growth_mb": growth, "seconds": seconds})
            take.unlink()
        if len(record["takes"]) >= 2:
            first, last = record["takes"][0], record["takes"][-1]
            ratio = (last["growth_mb"] / first["growth_mb"]) / (last["frames"] / first["frames"])
            print(f"growth per frame, longest over shortest: {ratio:.2f} (1.00 is linear)")
            record["linearity"] = ratio
        print(json.dumps(record))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
