"""SIGTERM is handled like Ctrl-C; bad output paths and damaged files are one-line errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import h5py
import pytest
from process_table import processes_of
from test_cli import TINY_RUN, run_cli

from coordinator import cli
from coordinator.run import signals
from coordinator.run.results import read_results

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.integration
@pytest.mark.parametrize(("how", "code", "said", "message"), [
    (signal.SIGTERM, 143, "terminated (SIGTERM)", "terminated"),
    (signal.SIGINT, 130, "interrupted", "interrupted"),
])
def test_a_signal_stops_the_nodes_and_closes_the_file(tmp_path, how, code, said, message):
    """A three-process Stokes run gets SIGTERM (or SIGINT, what Ctrl-C sends) once it has
    committed steps: exit 143 (130), the numbers of the user guide's table, which shells
    and batch schedulers read (128 + the signal); the file says failed / terminated
    (interrupted) with every committed step, no node process is left."""
    assert code == 128 + how
    out = tmp_path / "run.h5"
    run_id = f"signal{uuid.uuid4().hex[:8]}"
    command = [sys.executable, "-m", "coordinator.cli", "run", "--quiet", "--out", str(out),
               "--run-id", run_id, "--set", "geometry.elements=16", "--set", "run.t_end=400"]
    run = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert run.poll() is None, run.communicate()
            if out.exists():
                try:
                    if read_results(out).n_steps >= 3:
                        break
                except ValueError:
                    pass
            time.sleep(0.1)
        run.send_signal(how)
        _, err = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == code, err
    assert said in err and str(out) in err
    results = read_results(out)
    assert (results.status, results.attrs["message"]) == ("failed", message)
    assert results.n_steps >= 3
    assert list(results.steps["step"]) == list(range(1, results.n_steps + 1))
    deadline = time.monotonic() + 60  # guards against a hang: the loop ends when they go
    while processes_of(run_id) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_of(run_id) == []


@pytest.mark.parametrize("case", ["empty", "directory", "scene"])
def test_a_bad_output_is_refused_before_any_work(capsys, tmp_path, case):
    scene = tmp_path / "scene.toml"
    scene.write_text('[geometry]\nkind = "arc"\nelements = 8\n[fluid]\nmodel = "uniform"\n')
    before = scene.read_text()
    out, message = {"empty": ("", "--out: empty file name"),
                    "directory": (str(tmp_path), "is a directory"),
                    "scene": (str(scene), "is the scene file itself")}[case]
    code, _, err = run_cli(capsys, "run", str(scene), "--in-process", "--quiet",
                           "--overwrite", "--out", out)
    assert code == cli.EXIT_BAD_INPUT and message in err and err.count("\n") == 1, err
    assert scene.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


def test_info_on_a_truncated_file_says_damaged(capsys, tmp_path):
    path = tmp_path / "run.h5"
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(path),
                           *TINY_RUN)
    assert code == 0, err
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(OSError):  # HDF5 itself cannot open it
        h5py.File(path, "r", locking=False).close()
    old = time.time() - 60
    os.utime(path, (old, old))
    code, _, err = run_cli(capsys, "info", str(path))
    assert code == cli.EXIT_BAD_INPUT
    assert "damaged (truncated or corrupt)" in err and "being written" not in err, err


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the drop
def test_a_sigterm_dropped_in_a_callback_still_stops_the_run_at_its_next_step():
    """The CLI's SIGTERM handler raises wherever the main thread is; inside a weakref or
    ctypes callback the exception is printed and dropped (a run once finished with exit
    0 after its SIGTERM). The handler remembers it, and the run's progress callback
    raises it at the next committed step."""
    import ctypes

    steps = []
    progress = signals.checked_progress(steps.append)
    progress({"t": 0.44})
    ctypes.CFUNCTYPE(None)(lambda: signals.on_sigterm(signal.SIGTERM, None))()  # dropped
    try:
        with pytest.raises(signals.Terminated):
            progress({"t": 0.88})
    finally:
        signals.forget_signals()
    assert steps == [{"t": 0.44}]
