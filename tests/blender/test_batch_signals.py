"""The batch stopped by real signals: Ctrl-C (SIGINT to the process group), SIGTERM, and SIGKILL then a
rerun, on a library of 20 takes and on a 100,000-frame take. Nothing runs on, nothing is left behind."""

import gzip
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from eld_blender.core.bvh import read_bvh, write_bvh

from .takes import REPO


def _outputs(out: Path) -> set[str]:
    return {p.name for p in out.glob("*.bvh")} if out.exists() else set()


def _temporary(out: Path) -> list[str]:
    return [p.name for p in out.iterdir() if p.name.startswith(".")] if out.exists() else []


def _processes_of(marker: str) -> list[int]:
    """Live processes started for this test (by the marker in their environment; Linux's /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if f"ELD_TEST_RUN={marker}".encode() in (entry / "environ").read_bytes().split(b"\0"):
                    found.append(int(entry.name))
            except OSError:
                pass
    return found


def _start(inputs, out: Path, tmp_path: Path, *flags) -> tuple[subprocess.Popen, str]:
    marker = uuid.uuid4().hex
    env = dict(os.environ, PYTHONPATH=str(REPO), BLENDER_USER_RESOURCES=str(tmp_path / "user"), ELD_TEST_RUN=marker)
    command = [sys.executable, "-m", "eld_blender.batch", *map(str, inputs), "-o", str(out), *map(str, flags)]
    log = open(tmp_path / f"stderr-{marker}.txt", "w")  # noqa: SIM115  (closed with the process)
    proc = subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
    return proc, marker


def _wait_until(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def twenty_takes(tmp_path_factory, cmu_dir):
    root = tmp_path_factory.mktemp("twenty")
    with gzip.open(cmu_dir / "02_10.bvh.gz", "rb") as handle:  # 2,646 frames each
        data = handle.read()
    for k in range(20):
        (root / f"take_{k:02d}.bvh").write_bytes(data)
    return root


@pytest.mark.parametrize("signum, code, to_group", [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)])
def test_a_signal_stops_the_batch_at_once_writes_the_report_and_the_rerun_resumes(
    twenty_takes, tmp_path, signum, code, to_group
):
    out, report_path = tmp_path / "out", tmp_path / "report.json"
    proc, marker = _start([twenty_takes], out, tmp_path, "--jobs", "2", "--report", report_path)
    _wait_until(lambda: len(_outputs(out)) >= 3, 120, "three outputs")
    (os.killpg if to_group else os.kill)(proc.pid, signum)  # a terminal's Ctrl-C goes to the whole group
    assert proc.wait(timeout=20) == code
    _wait_until(lambda: not _processes_of(marker), 5, "the workers to end")
    written = _outputs(out)
    time.sleep(2.0)
    assert _outputs(out) == written and not _temporary(out)  # nothing ran on, nothing half-written left
    report = json.loads(report_path.read_text())
    statuses = [r["status"] for r in report["files"]]
    assert set(statuses) <= {"ok", "interrupted"} and statuses.count("interrupted") >= 1, statuses
    assert report["totals"]["interrupted"] == statuses.count("interrupted")
    ok = {Path(r["path"]).name for r in report["files"] if r["status"] == "ok"}
    # Every file reported done is written; a worker stopped between its output's rename and its record
    # may leave one more written file per worker (whole: outputs are renamed into place), never a part.
    assert ok <= written and len(written - ok) <= 2, (ok, written)
    for name in written:
        assert read_bvh(out / name).n_frames == 2646
    proc, _ = _start([twenty_takes], out, tmp_path, "--skip-existing", "--report", report_path, "--quiet")
    assert proc.wait(timeout=300) == 0
    report = json.loads(report_path.read_text())
    assert report["totals"]["skipped"] == len(written) and report["totals"]["ok"] == 20 - len(written)
    assert len(_outputs(out)) == 20 and not _temporary(out)


@pytest.fixture(scope="module")
def long_take(tmp_path_factory):
    from benchmarks.speed import joined_take

    path = tmp_path_factory.mktemp("long") / "long_100000.bvh"
    write_bvh(joined_take(100_000), path)
    return path


def test_a_100000_frame_take_interrupted_while_written_leaves_nothing_and_after_sigkill_the_rerun_cleans_up(
    long_take, tmp_path
):
    out = tmp_path / "out"
    for signum in (signal.SIGINT, signal.SIGKILL):
        proc, marker = _start([long_take], out, tmp_path)
        _wait_until(lambda: bool(_temporary(out)), 300, "the output being written")
        os.kill(proc.pid, signum)
        assert proc.wait(timeout=30) == (130 if signum == signal.SIGINT else -signal.SIGKILL)
        assert not _outputs(out)
        if signum == signal.SIGINT:
            assert not _temporary(out)  # removed on the way out
        else:
            assert _temporary(out)  # a killed process cannot clean up: the next run must
    proc, _ = _start([long_take], out, tmp_path, "--quiet")  # no --skip-existing: a plain rerun cleans up too
    assert proc.wait(timeout=600) == 0
    assert _outputs(out) == {"long_100000.bvh"} and not _temporary(out)


def test_after_sigkill_of_the_run_its_workers_stop_quietly_and_the_rerun_finishes(twenty_takes, tmp_path):
    out = tmp_path / "out"
    proc, marker = _start([twenty_takes], out, tmp_path, "--jobs", "2")
    _wait_until(lambda: len(_outputs(out)) >= 2, 120, "two outputs")
    os.kill(proc.pid, signal.SIGKILL)  # the run cannot stop its workers: they must notice and stop
    proc.wait(timeout=10)
    _wait_until(lambda: not _processes_of(marker), 5, "the orphaned workers to stop")
    written = _outputs(out)
    time.sleep(1.5)
    assert _outputs(out) == written  # no orphan finished a file after the run was gone
    log = (tmp_path / f"stderr-{marker}.txt").read_text()
    assert "Traceback" not in log and "BrokenPipeError" not in log, log[-2000:]
    proc, _ = _start([twenty_takes], out, tmp_path, "--skip-existing", "--quiet")
    assert proc.wait(timeout=300) == 0
    assert len(_outputs(out)) == 20 and not _temporary(out)  # what the killed run left is cleaned up


def test_a_second_ctrl_c_ends_the_run_at_once(twenty_takes, tmp_path):
    out = tmp_path / "out"
    proc, marker = _start([twenty_takes], out, tmp_path, "--jobs", "2")
    _wait_until(lambda: len(_processes_of(marker)) == 2 and _outputs(out), 120, "a worker at work")
    workers = [pid for pid in _processes_of(marker) if pid != proc.pid]
    for pid in workers:
        os.kill(pid, signal.SIGSTOP)  # a worker that cannot answer: the first Ctrl-C would wait for it
    started = time.monotonic()
    os.kill(proc.pid, signal.SIGINT)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=10) == 130
    assert time.monotonic() - started < 2.0  # not the 3 s the first one would give the workers
    _wait_until(lambda: not _processes_of(marker), 5, "the stopped workers to be killed")
