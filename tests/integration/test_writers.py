"""Real runs against one results file (issue 26, "Files"): a second run is refused while
the first writes; a file whose writer was killed (kill -9) is taken over by ``--resume`` at
once; a full file system (a 3 MB tmpfs) ends the run with exit 1 and a consistent file
that ``--resume`` completes to the clean run's results.

Every run is a ``python -P -m coordinator.cli`` process of this tree; the tests wait for
events (the writer's lock, a checkpoint in the file), never for a fixed time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coordinator.run.results import read_results, writer_pid
from coordinator.run.results.lock import lock_path

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
STOKES = ["--set", "geometry.elements=16", "--set", "run.t_end=200", "--set", "inflow.t1=5",
          "--set", "inflow.t2=10", "--set", "output.checkpoint_every=7"]
WAIT = 120.0
"""Seconds an awaited event may take on a loaded machine before the test fails."""


def _cli(*argv: str, cwd: Path | None = None, **popen) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-P", "-m", "coordinator.cli", *argv], env=env,
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **popen)


def _await(condition, process: subprocess.Popen, what: str) -> None:
    deadline = time.monotonic() + WAIT
    while not condition():
        assert process.poll() is None, f"the run ended before {what}: {process.stderr.read()}"
        assert time.monotonic() < deadline, f"no {what} within {WAIT:g} s"
        time.sleep(0.01)


def _checkpointed(path: Path) -> bool:
    try:
        return bool(read_results(path).checkpoints)
    except ValueError:
        return False


def _same_steps(a, b) -> None:
    assert a.steps.keys() == b.steps.keys()
    for name in a.steps:
        if name != "wall_time":
            assert np.array_equal(a.steps[name], b.steps[name], equal_nan=True), name


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.kill()
    process.communicate()


def test_a_second_run_for_the_same_file_is_refused_overwrite_included(tmp_path):
    out = tmp_path / "run.h5"
    first = _cli("run", "pancake-uniform", "--in-process", "--quiet", "--out", str(out))
    try:
        _await(lambda: writer_pid(out) == first.pid, first, "writer's lock")
        first.send_signal(signal.SIGSTOP)  # held mid-run while the second one tries
        try:
            second = _cli("run", "pancake-uniform", "--in-process", "--quiet", "--out",
                          str(out), "--overwrite")
            _, err = second.communicate(timeout=WAIT)
        finally:
            first.send_signal(signal.SIGCONT)
        assert second.returncode == 2
        assert err.strip() == (
            f"inflatables: error: results file {str(out)!r} is being written by another run "
            f"(process {first.pid} holds {lock_path(out)}); wait for it to end or stop it, "
            "or write another file with --out")
        _, err = first.communicate(timeout=WAIT)
        assert first.returncode == 0, err
    finally:
        _stop(first)
    results = read_results(out)  # the first run's, whole: the second truncated nothing
    assert results.status == "ok" and results.n_steps == results.attrs["steps"] == 1137
    assert list(results.steps["step"]) == list(range(1, 1138))
    assert not lock_path(out).exists()


def test_resume_right_after_a_kill_takes_the_file_over(tmp_path):
    clean = _cli("run", "--in-process", "--quiet", "--out", str(tmp_path / "clean.h5"),
                 *STOKES)
    out = tmp_path / "killed.h5"
    killed = _cli("run", "--in-process", "--quiet", "--out", str(out), *STOKES)
    try:
        _await(lambda: _checkpointed(out), killed, "checkpoint")
        killed.send_signal(signal.SIGKILL)
        killed.communicate()
        resumed = _cli("run", "--in-process", "--quiet", "--resume", str(out))
        _, err = resumed.communicate(timeout=WAIT)
        assert resumed.returncode == 0, err
        assert "ended without closing it (killed or crashed); taking it over" in err
        assert clean.wait(timeout=WAIT) == 0
    finally:
        _stop(killed)
        _stop(clean)
    _same_steps(read_results(tmp_path / "clean.h5"), read_results(out))
    assert not lock_path(out).exists()


def _mount_tmpfs(where: Path, size: str, remount: bool = False) -> bool:
    options = f"remount,size={size}" if remount else f"size={size}"
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
                          capture_output=True)
    return done.returncode == 0


def test_a_full_tmpfs_ends_the_run_cleanly_and_resume_completes_it(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or not _mount_tmpfs(disk, "3m"):
        pytest.skip("mounting a tmpfs needs root here (the injected ENOSPC of "
                    "tests/unit/coordinator/test_results_files.py runs everywhere)")
    try:
        scene = ["pancake-uniform", "--in-process", "--quiet", "--set", "run.t_end=150"]
        clean = _cli("run", *scene, "--out", str(tmp_path / "clean.h5"))
        assert clean.wait(timeout=WAIT) == 0, clean.stderr.read()
        out = disk / "run.h5"
        full = _cli("run", *scene, "--out", str(out))
        _, err = full.communicate(timeout=WAIT)
        assert full.returncode == 1  # not a segmentation fault (139)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "No space left on device" in lines[0], err
        broken = read_results(out)
        assert broken.status == "failed"
        rows = broken.n_steps
        assert 0 < rows == broken.attrs["steps"] == broken.attrs["steps_written"] < 341
        assert list(broken.steps["step"]) == list(range(1, rows + 1))
        assert np.all(np.diff(broken.steps["time"]) > 0)  # no zero rows
        assert max(broken.checkpoints) <= rows
        assert _mount_tmpfs(disk, "40m", remount=True)  # room made
        resumed = _cli("run", "--in-process", "--quiet", "--resume", str(out))
        _, err = resumed.communicate(timeout=WAIT)
        assert resumed.returncode == 0, err
        _same_steps(read_results(tmp_path / "clean.h5"), read_results(out))
        assert not lock_path(out).exists()
    finally:
        subprocess.run(["umount", str(disk)], check=True)
