"""Resume: a run continued from a checkpoint gives the results of an uninterrupted run.

In-process (the time loop with a checkpoint of its own state), and end to end: a killed
(SIGKILL) or terminated (SIGTERM) three-process run continued with ``inflatables run
--resume FILE``: every step once, in order, equal to the uninterrupted run in every field
but the wall times.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from process_table import processes_of
from same_steps import assert_same_steps
from test_cli import TINY_RUN, run_cli
from threadpoolctl import threadpool_limits

from coordinator import cli
from coordinator.run.claims import claim_path, socket_path
from coordinator.run.results import MemoryRecorder, read_results
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

ROOT = Path(__file__).resolve().parents[3]
COARSE = ("geometry.elements=16", "run.t_end=40", "inflow.t1=5", "inflow.t2=10",
          "output.checkpoint_every=7")
SUMMARY = ("steps", "rejected_steps", "mean_coupling_iterations", "final_time", "final_volume",
           "target_volume", "status", "message")


@pytest.mark.parametrize("more", [(), ("structure.time_scheme=bdf2",),
                                  ("structure.time_scheme=generalized-alpha",),
                                  ("run.dt=3.0", "coupling.acceleration=aitken",
                                   "coupling.max_iterations=6"),
                                  ("coupling.scheme=parallel",)])
def test_a_run_resumed_from_a_checkpoint_equals_the_uninterrupted_run(more):
    """Stokes with IQN-ILS (columns reused across steps), BDF2 (the state one step back),
    generalized-alpha (the accelerations, the panels' and the target volume's rates),
    a large dt with Aitken (step halvings and regrowth: the clock's state) and the
    parallel scheme (its interface prediction and joint-vector weight)."""
    scene = load_scene(None, [*COARSE, *more])
    with threadpool_limits(1):
        full = MemoryRecorder()
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), full)
        assert summary.status == "ok", summary.message
        for step, t, states in full.checkpoints[1:3]:
            part = MemoryRecorder()
            part.steps = [dict(s) for s in full.steps if s["step"] <= step]
            resumed = run_coupled(scene, StructureComponent(), FluidComponent(), part,
                                  resume={"step": step, "time": t, "states": states})
            assert_same_steps(full.steps, part.steps)
            for name in ("steps", "rejected_steps", "mean_coupling_iterations", "rejections"):
                assert getattr(resumed, name) == getattr(summary, name), name
    if more and more[0] == "run.dt=3.0":
        assert summary.rejected_steps > 0  # the case does exercise the step control


def _start(out: Path, run_id: str, *extra: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "coordinator.cli", "run", "--quiet", "--out", str(out),
               "--run-id", run_id, *[item for key in COARSE for item in ("--set", key)],
               "--set", "run.t_end=400", *extra]
    return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_steps(run: subprocess.Popen, out: Path, steps: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert run.poll() is None, run.communicate()
        if out.exists():
            try:
                if read_results(out).n_steps >= steps:
                    return
            except ValueError:
                pass
        time.sleep(0.05)
    raise AssertionError("the run did not get going")


@pytest.mark.integration
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM])
def test_a_killed_or_terminated_run_resumes_to_the_uninterrupted_results(tmp_path, how):
    reference = tmp_path / "reference.h5"
    code = cli.main(["run", "--in-process", "--quiet", "--out", str(reference),
                     *[item for key in COARSE for item in ("--set", key)],
                     "--set", "run.t_end=400"])
    assert code == 0
    out = tmp_path / "run.h5"
    run_id = f"resume{uuid.uuid4().hex[:8]}"
    run = _start(out, run_id)
    try:
        _wait_for_steps(run, out, 30)
        run.send_signal(how)
        run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    deadline = time.monotonic() + 60  # guards against a hang: the loop ends when they go
    while processes_of(run_id) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_of(run_id) == []  # the nodes left with their coordinator
    leftovers = (socket_path(run_id), Path(f"{socket_path(run_id)}.lock"), claim_path(run_id))
    if how == signal.SIGTERM:  # a terminated coordinator removes its socket and claim
        assert not any(path.exists() for path in leftovers), leftovers
    else:  # a killed one cannot (a later claim of the id takes them over): tidy up
        for path in leftovers:
            path.unlink(missing_ok=True)
    interrupted = read_results(out)
    assert interrupted.status == ("running" if how == signal.SIGKILL else "failed")
    if how == signal.SIGKILL:  # the dead writer's file: older than a live run's flushes
        old = time.time() - 60
        os.utime(out, (old, old))
    resume = subprocess.run([sys.executable, "-m", "coordinator.cli", "run", "--quiet",
                             "--resume", str(out)], cwd=ROOT, capture_output=True, text=True,
                            timeout=300)
    assert resume.returncode == 0, resume.stderr
    assert "resume: " in resume.stderr and "from step" in resume.stderr
    a, b = read_results(reference), read_results(out)
    assert list(b.steps["step"]) == list(range(1, b.n_steps + 1))
    for name in a.steps:
        if name != "wall_time":
            np.testing.assert_array_equal(a.steps[name], b.steps[name], err_msg=name)
    for name in SUMMARY:
        assert a.attrs[name] == b.attrs[name], name
    assert sorted(a.checkpoints) == sorted(b.checkpoints)


def test_resume_refuses_what_it_cannot_continue(capsys, tmp_path):
    finished = tmp_path / "finished.h5"
    assert cli.main(["run", "--in-process", "--quiet", "--out", str(finished),
                     *TINY_RUN]) == 0
    capsys.readouterr()
    cases = [
        (["--resume", str(finished)], "the run finished (status ok); nothing to resume"),
        (["--resume", str(finished), "--set", "run.dt=0.1"], "--set does not apply"),
        (["--resume", str(finished), "--out", str(tmp_path / "x.h5")], "--out does not apply"),
        (["--resume", str(tmp_path / "missing.h5")], "no such file"),
    ]
    for argv, message in cases:
        code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", *argv)
        assert code == cli.EXIT_BAD_INPUT and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "x.h5").exists()


def test_a_file_a_live_run_writes_is_not_resumed(capsys, tmp_path):
    from coordinator.run.results import ResultWriter

    path = tmp_path / "live.h5"
    writer = ResultWriter(path, load_scene(None))
    try:
        code, _, err = run_cli(capsys, "run", "--in-process", "--resume", str(path))
    finally:
        writer.close(None)
    assert code == cli.EXIT_BAD_INPUT and "a run is still writing it" in err
