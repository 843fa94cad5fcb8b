"""Error-controlled time steps (``coordinator.run.adaptive``): the estimate, the clock and
a run under a tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.run.adaptive import ERROR_CONSTANTS, AdaptiveClock, LocalErrorEstimate
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from structure_node.component import StructureComponent

ORDERS = {"backward-euler": 1, "bdf2": 2, "generalized-alpha": 2}


@pytest.mark.parametrize("scheme", sorted(ORDERS))
def test_the_estimate_is_the_schemes_local_error_on_a_polynomial_of_its_order_plus_one(scheme):
    """y = t^(q+1): the extrapolation through the last q + 1 points misses by exactly
    dt (dt + dt_1) ... y^(q+1) / (q+1)!, so the estimate is exactly C_{q+1} dt^(q+1) y^(q+1)
    (variable steps), the scheme's local error term."""
    q = ORDERS[scheme]
    estimate = LocalErrorEstimate(scheme, q, pressure_floor=1.0)
    times = [0.0, 0.3, 0.5, 0.9][: q + 1]
    for t in times:
        estimate.commit(t, np.array([[t ** (q + 1), 0.0]]), 2.0 * t ** (q + 1))
    t_next, dt = 1.2, 1.2 - times[-1]
    shape, pressure = estimate.estimate(t_next, np.array([[t_next ** (q + 1), 0.0]]),
                                        2.0 * t_next ** (q + 1))
    expected = ERROR_CONSTANTS[scheme] * dt ** (q + 1) * math.factorial(q + 1)
    assert shape == pytest.approx(expected, rel=1e-12)
    # the pressure relative to its largest value so far (here the new one, 2 * 1.2^(q+1))
    assert pressure == pytest.approx(expected / t_next ** (q + 1), rel=1e-12)


def test_the_estimate_needs_its_history():
    estimate = LocalErrorEstimate("bdf2", 2, pressure_floor=1.0)
    estimate.commit(0.0, np.zeros((1, 2)), 0.0)
    estimate.commit(0.1, np.zeros((1, 2)), 0.0)
    assert all(math.isnan(e) for e in estimate.estimate(0.2, np.zeros((1, 2)), 0.0))
    estimate.commit(0.2, np.zeros((1, 2)), 0.0)
    assert estimate.estimate(0.3, np.zeros((1, 2)), 0.0) == (0.0, 0.0)


def test_the_clock_lands_on_every_breakpoint_and_on_t_end():
    """Steps are shortened to end on a kink, or stretched (by less than half a step) to
    end on it, and never pass one."""
    clock = AdaptiveClock(10.0, 0.7, 1e-3, (2.0, 5.5, 7.5), order=2)
    ends = []
    while not clock.finished:
        t, dt = clock.next_step()
        assert dt > 0.0
        clock.accept(0.01)  # small errors: the steps grow to the largest
        ends.append(clock.now)
        assert clock.now == t + dt or clock.now in (2.0, 5.5, 7.5, 10.0)
    for kink in (2.0, 5.5, 7.5, 10.0):
        assert kink in ends
    steps = np.diff([0.0, *ends])
    assert steps.max() <= 0.7 * 1.5 + 1e-12 and ends[-1] == 10.0


def test_the_controller_shrinks_on_a_large_error_and_grows_boundedly():
    clock = AdaptiveClock(100.0, 1.0, 1e-3, (), order=1)
    clock.dt = 0.1
    assert clock.reject(100.0)  # r = 100: at least a fifth of the step
    assert clock.dt == pytest.approx(0.02)
    clock.accept(1e-8)  # a tiny error: at most twice the step
    assert clock.dt == pytest.approx(0.04)
    clock.dt = 1e-3
    assert not clock.reject(4.0)  # already the smallest step


def _arc_run(tolerance: float, recorder=None, **kw):
    scene = load_scene("arc-uniform", [
        "structure.time_scheme=bdf2", "run.t_end=2.0", "run.dt=0.2", "inflow.t1=0.5",
        "inflow.t2=1.0", "geometry.elements=16", "geometry.hinge_refinement=0",
        f"run.time_tolerance={tolerance}", "output.checkpoint_every=5"])
    recorder = MemoryRecorder() if recorder is None else recorder
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), None, recorder, **kw)
    assert summary.status == "ok", summary.message
    return summary, recorder


def test_an_error_controlled_run_meets_its_tolerance_and_lands_on_the_kinks():
    summary, recorder = _arc_run(1e-6)
    times = [step["time"] for step in recorder.steps]
    for kink in (0.5, 1.0, 1.5, 2.0):
        assert kink in times
    errors = np.array([step["error_shape"] for step in recorder.steps])
    assert np.all(np.isnan(errors[:2])) and np.nanmax(errors) <= 1e-6
    assert len(set(step["dt"] for step in recorder.steps)) > 5  # the steps do adapt
    tighter = _arc_run(1e-8)[1]
    assert len(tighter.steps) > len(recorder.steps)


def test_an_error_controlled_run_resumed_from_a_checkpoint_equals_the_uninterrupted_run():
    summary, full = _arc_run(1e-6)
    step, t, states = full.checkpoints[1]
    part = MemoryRecorder()
    part.steps = [dict(s) for s in full.steps if s["step"] <= step]
    _arc_run(1e-6, part, resume={"step": step, "time": t, "states": states})
    assert [s["time"] for s in part.steps] == [s["time"] for s in full.steps]
    for x, y in zip(full.steps, part.steps, strict=True):
        np.testing.assert_array_equal(x["dofs"], y["dofs"])
