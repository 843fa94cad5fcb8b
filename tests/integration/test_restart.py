"""A dying or hung node costs a restart, not the run (docs/design.md#wire-protocol).

A coarse three-process Stokes run; one node is killed (SIGKILL) or stopped (SIGSTOP, found
by the call timeout) after some committed steps. The coordinator starts a new node,
restores both components and itself from the last checkpoint and redoes the steps after
it: the run completes with the results of an uninterrupted run, bit for bit, and the
restart is recorded (time, node, cause). After ``run.max_restarts`` the run stops with a
clear message.
"""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from process_table import processes_of
from same_steps import assert_same_steps
from threadpoolctl import threadpool_limits

from coordinator.run.claims import new_run_id
from coordinator.run.launcher import launch_nodes
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

pytestmark = pytest.mark.integration

COARSE = ["geometry.elements=16", "run.t_end=17.6", "inflow.t1=5", "inflow.t2=10",
          "output.checkpoint_every=5"]


def _reference(scene):
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok"
    return summary, recorder.steps


def _faulty_run(scene, victim: str, how: int, after_steps: int, call_timeout: float = 30.0):
    """A three-process run whose ``victim`` node gets signal ``how`` once the run has
    committed ``after_steps`` steps."""
    run_id = new_run_id()
    recorder = MemoryRecorder()
    hit: list[int] = []
    with launch_nodes(run_id, ["structure", "fluid"], call_timeout=call_timeout) as started:
        process = next(node for node in started.processes if node.name == victim)

        def strike():
            while len(recorder.steps) < after_steps:
                time.sleep(0.005)
            os.kill(process.pid, how)
            hit.append(process.pid)

        threading.Thread(target=strike, daemon=True).start()
        with threadpool_limits(1):  # (a stopped node is SIGKILLed by the restart)
            summary = run_coupled(scene, started["structure"], started["fluid"], recorder,
                                  restart=started.restart)
    assert hit, "the node was not hit"
    return summary, recorder.steps, run_id


@pytest.mark.parametrize("victim", ["fluid", "structure"])
def test_a_killed_node_is_restarted_and_the_run_is_bit_identical(victim):
    scene = load_scene(None, COARSE)
    reference, reference_steps = _reference(scene)
    summary, steps, run_id = _faulty_run(scene, victim, signal.SIGKILL, after_steps=13)
    assert summary.status == "ok", summary.message
    assert_same_steps(reference_steps, steps)
    assert [entry["node"] for entry in summary.restarts] == [victim]
    restart = summary.restarts[0]
    assert restart["step"] == 10 and restart["time"] >= 13 * 0.44 - 1e-9  # back to step 10
    assert "gone" in restart["cause"]
    assert summary.steps == reference.steps
    assert summary.mean_coupling_iterations == reference.mean_coupling_iterations
    assert processes_of(run_id) == []


def test_a_stopped_node_is_found_by_the_call_timeout_and_replaced():
    scene = load_scene(None, COARSE)
    _, reference_steps = _reference(scene)
    # the call timeout is what finds the stopped node, so it must end before zenoh's lease
    # (10 s), after which the stopped node's token goes and the death path finds it (seen
    # with 10 s); it also bounds every call of the fresh node (instantiate loads the
    # compiled kernels), which took more than 2 s on a loaded machine: 5 s
    summary, steps, run_id = _faulty_run(scene, "fluid", signal.SIGSTOP, after_steps=8,
                                         call_timeout=5.0)
    assert summary.status == "ok", summary.message
    assert_same_steps(reference_steps, steps)
    assert [entry["node"] for entry in summary.restarts] == ["fluid"]
    assert "no answer within 5 s" in summary.restarts[0]["cause"]
    deadline = time.monotonic() + 60  # guards against a hang: the loop ends when they go
    while processes_of(run_id) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_of(run_id) == []


def test_after_max_restarts_the_run_stops_with_a_clear_message():
    scene = load_scene(None, [*COARSE, "run.max_restarts=0"])
    with pytest.raises(RuntimeError, match=r"the fluid node failed again after 0 restart\(s\) "
                       r"\(run.max_restarts = 0\)"):
        _faulty_run(scene, "fluid", signal.SIGKILL, after_steps=6)
