"""Three processes over zenoh give the in-process results (docs/design.md#coupling, #wire-protocol).

A coarse pancake (16 elements, 20 steps of dt = 0.44, a fast inflow so the walls move)
runs once with the components in this process and once as real structure and fluid
node processes started by the launcher; every recorded step must agree to 1e-12. The
uniform fluid starts no fluid process and sends no fluid message; two runs at the same
time give the results they give alone; no node process survives a test.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from process_table import processes_of
from threadpoolctl import threadpool_limits

from coordinator.run.claims import new_run_id, socket_path
from coordinator.run.launcher import launch_nodes
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import OUTPUT_FIELDS, load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from inflatables.wire.proxy import messages_sent
from structure_node.component import StructureComponent

pytestmark = pytest.mark.integration

COARSE = ["geometry.elements=16", "run.t_end=8.8", "run.dt=0.44", "inflow.t1=1", "inflow.t2=2"]
FIELDS = (*(name for name in OUTPUT_FIELDS if name != "wall_time"), "time", "dt")
SUMMARY = (
    "status",
    "message",
    "steps",
    "rejected_steps",
    "mean_coupling_iterations",
    "final_time",
    "final_volume",
    "target_volume",
)


def coarse_scene(model: str, *more: str):
    return load_scene(None, [*COARSE, f"fluid.model={model}", *more])


def run_in_process(scene):
    """Run with direct calls, BLAS on one thread like the nodes (same round-off)."""
    recorder = MemoryRecorder()
    fluid = None if scene["fluid"]["model"] == "uniform" else FluidComponent()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), fluid, recorder=recorder)
    return summary, recorder.steps


def run_three_process(scene, run_id: str):
    """Run over zenoh; returns summary, steps, started process names, messages sent."""
    uniform = scene["fluid"]["model"] == "uniform"
    recorder = MemoryRecorder()
    try:
        with launch_nodes(run_id, ["structure"] if uniform else ["structure", "fluid"]) as nodes:
            names = [p.name for p in nodes.processes]
            # the coordinator's own linear algebra (IQN-ILS) on one BLAS thread as well,
            # as `inflatables run` does: the parallel scheme's joint vector is long
            # enough for OpenBLAS to split its products otherwise (other round-off)
            with threadpool_limits(1):
                summary = run_coupled(scene, nodes["structure"],
                                      None if uniform else nodes["fluid"], recorder=recorder)
    finally:
        assert processes_of(run_id) == [], "node processes left behind"
        assert not socket_path(run_id).exists()
    return summary, recorder.steps, names, messages_sent(run_id)


def assert_same_run(expected, got, tol: float = 1e-12) -> None:
    (summary_a, steps_a), (summary_b, steps_b) = expected, got
    for name in SUMMARY:
        a, b = getattr(summary_a, name), getattr(summary_b, name)
        if isinstance(a, float):
            assert math.isclose(a, b, rel_tol=tol, abs_tol=tol), name
        else:
            assert a == b, name
    assert len(steps_a) == len(steps_b) == summary_a.steps
    for a, b in zip(steps_a, steps_b, strict=True):
        for name in FIELDS:
            np.testing.assert_allclose(b[name], a[name], rtol=tol, atol=tol, err_msg=name)


@pytest.fixture(scope="module")
def solo():
    """In-process results of the coarse scene per fluid model (computed once)."""
    cache: dict[str, tuple] = {}

    def get(model: str):
        if model not in cache:
            cache[model] = run_in_process(coarse_scene(model))
        return cache[model]

    return get


@pytest.mark.parametrize("model", ["uniform", "potential", "stokes"])
def test_three_process_equals_in_process(model: str, solo) -> None:
    expected = solo(model)
    assert expected[0].steps >= 5, expected[0].message  # a comparison with substance
    summary, steps, names, sent = run_three_process(coarse_scene(model), new_run_id())
    assert_same_run(expected, (summary, steps))
    # each node reports its peak memory with its answers; in process there is one process
    assert set(expected[0].peak_memory) == {"coordinator"}
    assert set(summary.peak_memory) == {"coordinator", *names}
    assert all(peak > 20e6 for peak in summary.peak_memory.values())  # Python + numpy
    if model == "uniform":
        assert names == ["structure"]
        assert "fluid" not in sent
    else:
        assert names == ["structure", "fluid"]
        # one fluid solve per coupling iteration, plus instantiate/initialize/terminate
        assert sent["fluid"] >= sum(s["coupling_iterations"] for s in steps) + 3


def test_parallel_scheme_three_process_equals_in_process() -> None:
    """The parallel scheme's fluid call runs on a second thread while the structure
    solves: over zenoh both nodes work at once, and the iterates are those of the
    in-process run (the same arithmetic, only the waiting overlaps)."""
    scene = coarse_scene("stokes", "coupling.scheme=parallel")
    expected = run_in_process(scene)
    assert expected[0].status == "ok" and expected[0].steps >= 5, expected[0].message
    summary, steps, _, _ = run_three_process(scene, new_run_id())
    assert_same_run(expected, (summary, steps))


def test_uniform_run_sends_no_fluid_message(solo) -> None:
    run_id = new_run_id()
    summary, steps, names, sent = run_three_process(coarse_scene("uniform"), run_id)
    assert summary.status == "ok" and summary.mean_coupling_iterations == 1.0
    assert names == ["structure"]
    assert list(sent) == ["structure"]
    assert messages_sent(run_id).get("fluid", 0) == 0
    assert all(np.all(s["traction"] == 0.0) for s in steps)


def test_two_concurrent_runs_give_their_solo_results(solo) -> None:
    """A Stokes run and a uniform run at the same time, each equal to its solo run."""
    results: dict[str, tuple] = {}
    errors: list[BaseException] = []

    def run(model: str) -> None:
        try:
            results[model] = run_three_process(coarse_scene(model), new_run_id())
        except BaseException as error:  # reported by the main thread
            errors.append(error)

    threads = [threading.Thread(target=run, args=(m,)) for m in ("stokes", "uniform")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(300.0)
    assert not errors, errors
    for model in ("stokes", "uniform"):
        summary, steps, _, _ = results[model]
        assert_same_run(solo(model), (summary, steps))


@pytest.mark.slow
def test_two_concurrent_stokes_runs_with_different_scenes() -> None:
    scenes = {"16": coarse_scene("stokes"), "20": coarse_scene("stokes", "geometry.elements=20")}
    expected = {k: run_in_process(s) for k, s in scenes.items()}
    results: dict[str, tuple] = {}

    def run(key: str) -> None:
        results[key] = run_three_process(scenes[key], new_run_id())

    threads = [threading.Thread(target=run, args=(k,)) for k in scenes]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(600.0)
    for key in scenes:
        assert_same_run(expected[key], results[key][:2])


@pytest.mark.slow
def test_paper_resolution_stokes_start_three_process_equals_in_process() -> None:
    """64 elements and the paper's inflow, the first 20 steps."""
    scene = load_scene(None, ["run.t_end=8.8", "fluid.model=stokes"])
    expected = run_in_process(scene)
    summary, steps, names, _ = run_three_process(scene, new_run_id())
    assert names == ["structure", "fluid"]
    assert_same_run(expected, (summary, steps))


def test_two_interface_points_per_element_over_the_wire() -> None:
    """k = 2: the fluid gets 2 E + 1 interface nodes, the Hermite dofs stay E + 1 (E = 16
    elements plus the hinge refinement's 2 per level)."""
    scene = coarse_scene("stokes", "structure.interface_points=2")
    elements = 16 + 2 * scene["geometry"]["hinge_refinement"]
    expected = run_in_process(scene)
    summary, steps, _, _ = run_three_process(scene, new_run_id())
    assert expected[0].status == "ok", expected[0].message
    nodes = 2 * elements + 1
    assert steps[0]["X"].shape == (nodes, 2) and steps[0]["traction"].shape == (nodes, 2)
    assert steps[0]["dofs"].shape == (elements + 1, 4)
    assert_same_run(expected, (summary, steps))
