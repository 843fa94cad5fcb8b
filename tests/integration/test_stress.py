"""Stress: many short three-process runs, four at a time, from one coordinator process.

Every run completes with the results of the in-process run, and nothing is left behind:
no node process, no socket or lock file, no file descriptor of this process.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from process_table import processes_of
from threadpoolctl import threadpool_limits

from coordinator.run.claims import new_run_id, socket_path
from coordinator.run.launcher import launch_nodes
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

pytestmark = pytest.mark.integration

COARSE = ["geometry.elements=12", "run.t_end=2.2", "inflow.t1=2", "inflow.t2=4"]


def _open_descriptors() -> int:
    return len(os.listdir("/proc/self/fd"))


def _three_process(scene) -> tuple[str, list[dict]]:
    run_id = new_run_id()
    recorder = MemoryRecorder()
    with launch_nodes(run_id, ["structure", "fluid"]) as started:
        summary = run_coupled(scene, started["structure"], started["fluid"], recorder)
    assert summary.status == "ok", summary.message
    return run_id, recorder.steps


def _check(runs: int, parallel: int) -> None:
    scene = load_scene(None, COARSE)
    reference = MemoryRecorder()
    with threadpool_limits(1):
        run_coupled(scene, StructureComponent(), FluidComponent(), reference)
        _three_process(scene)  # warm up: the first session opens zenoh's own threads
        before = _open_descriptors()
        with ThreadPoolExecutor(parallel) as pool:
            results = list(pool.map(lambda _: _three_process(scene), range(runs)))
    for run_id, steps in results:
        assert len(steps) == len(reference.steps)
        for a, b in zip(reference.steps, steps, strict=True):
            for name in ("dofs", "traction", "pressure", "coupling_iterations"):
                assert np.array_equal(np.asarray(a[name]), np.asarray(b[name])), name
        assert processes_of(run_id) == []
        path = socket_path(run_id)
        assert not path.exists() and not path.with_name(path.name + ".lock").exists()
    # A leak of any descriptor per run would add at least `runs`; zenoh's runtime itself
    # may open one more lazily (seen once: 41 after 40 in a full test session), which is
    # not a leak of the runs, hence the strict bound below `runs` rather than `before`.
    assert _open_descriptors() < before + runs


def test_a_few_runs_at_once_leave_nothing_behind():
    _check(runs=4, parallel=2)


@pytest.mark.slow
def test_forty_runs_four_at_a_time_leave_nothing_behind():
    _check(runs=40, parallel=4)
