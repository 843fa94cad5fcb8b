"""A node killed during its start costs a restart, not the run (issue 26).

Two moments of the start, each reached by an event, not a delay: the fluid node killed
(SIGKILL) as soon as its process exists, before its liveliness token (the launcher's
``meanwhile``, called once the processes are started: its imports still to come), and
killed once it is alive, in its warm-up, before it answers the run's first call
(``instantiate``). Either
way the run completes with the results of an uninterrupted run, bit for bit, the restart is
recorded (time 0, step 0) and counts towards ``run.max_restarts``.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from process_table import processes_of
from same_steps import assert_same_steps
from threadpoolctl import threadpool_limits

from coordinator.run.claims import new_run_id
from coordinator.run.launcher import NodeStartError, launch_nodes
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

pytestmark = pytest.mark.integration

COARSE = ["geometry.elements=16", "run.t_end=4.4", "inflow.t1=5", "inflow.t2=10",
          "output.checkpoint_every=5"]


def _reference(scene) -> list[dict]:
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok"
    return recorder.steps


def _kill(run_id: str, name: str) -> int:
    """SIGKILL the node process of component ``name`` of run ``run_id``; its pid."""
    pids = [pid for pid in processes_of(run_id)
            if f"{name}_node.node".encode() in Path(f"/proc/{pid}/cmdline").read_bytes()]
    assert len(pids) == 1, pids
    os.kill(pids[0], signal.SIGKILL)
    return pids[0]


def test_a_node_killed_before_it_comes_alive_is_started_again():
    scene = load_scene(None, COARSE)
    reference = _reference(scene)
    run_id, recorder, killed = new_run_id(), MemoryRecorder(), []
    with launch_nodes(run_id, ["structure", "fluid"], start_restarts=1,
                      meanwhile=lambda: killed.append(_kill(run_id, "fluid"))) as started:
        assert [entry["node"] for entry in started.restarts] == ["fluid"]
        assert started.restarts[0]["cause"] == (
            f"fluid node (pid {killed[0]}) was killed by signal 9 before it came alive")
        with threadpool_limits(1):
            summary = run_coupled(scene, started["structure"], started["fluid"], recorder,
                                  restart=started.restart, restarted=started.restarts)
    assert summary.status == "ok", summary.message
    assert_same_steps(reference, recorder.steps)
    assert [(entry["node"], entry["step"], entry["time"]) for entry in summary.restarts] == [
        ("fluid", 0, 0.0)]
    assert processes_of(run_id) == []


def test_without_restarts_left_a_node_killed_in_its_start_ends_the_launch():
    run_id = new_run_id()
    with pytest.raises(NodeStartError, match=r"fluid node \(pid \d+\) exited with status -9 "
                       "before it came alive"), launch_nodes(
            run_id, ["structure", "fluid"], start_restarts=0,
            meanwhile=lambda: _kill(run_id, "fluid")):
        pass
    assert processes_of(run_id) == []


def test_a_node_killed_before_its_first_call_is_restarted_with_the_same_results():
    scene = load_scene(None, COARSE)
    reference = _reference(scene)
    run_id, recorder = new_run_id(), MemoryRecorder()
    with launch_nodes(run_id, ["structure", "fluid"]) as started:
        # alive: its token is there; its warm-up (compiled kernels loaded, two solves)
        # runs before it answers a call, and the first call is instantiate
        _kill(run_id, "fluid")
        with threadpool_limits(1):
            summary = run_coupled(scene, started["structure"], started["fluid"], recorder,
                                  restart=started.restart)
    assert summary.status == "ok", summary.message
    assert_same_steps(reference, recorder.steps)
    assert [(entry["node"], entry["step"], entry["time"]) for entry in summary.restarts] == [
        ("fluid", 0, 0.0)]
    assert "is gone" in summary.restarts[0]["cause"]
    assert processes_of(run_id) == []


def test_a_start_failure_after_max_restarts_names_the_node_and_the_limit():
    scene = load_scene(None, [*COARSE, "run.max_restarts=0"])
    run_id = new_run_id()
    with launch_nodes(run_id, ["structure", "fluid"]) as started:
        _kill(run_id, "fluid")
        with pytest.raises(RuntimeError, match=r"the fluid node failed during the start after "
                           r"0 restart\(s\) \(run.max_restarts = 0\)"), threadpool_limits(1):
            run_coupled(scene, started["structure"], started["fluid"], MemoryRecorder(),
                        restart=started.restart)
    assert processes_of(run_id) == []
