"""The global error estimate from companion runs (coordinator.analysis.error_estimate,
coordinator.run.companions), on runs whose errors are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coordinator.analysis.compare import Trajectory
from coordinator.analysis.error_estimate import RATIO_FLOOR, estimate, estimate_from, write_estimate
from coordinator.run.companions import companion_overrides, time_factor
from coordinator.run.results import read_results
from coordinator.run.scene import load_scene

ANGLE = 2.0
"""The arcs' angular span (rad), below pi: the Hausdorff distance of two concentric arcs of
the same span is the difference of their radii."""


def arc_run(elements: int, step: float, radius_error, pressure_error) -> Trajectory:
    """A run whose membrane at time t is the arc of radius 1 + 0.1 t + radius_error(t) over
    ANGLE, on ``elements`` Hermite elements, with steps of ``step``, and whose pressure is
    0.02 + pressure_error(t)."""
    nodes = np.linspace(0.0, ANGLE, elements + 1)  # the reference arc length of radius 1
    times = np.arange(0.0, 10.0 + 0.5 * step, step)
    dofs = np.empty((len(times), elements + 1, 4))
    for k, t in enumerate(times):
        radius = 1.0 + 0.1 * t + radius_error(t)
        dofs[k, :, 0], dofs[k, :, 1] = radius * np.cos(nodes), radius * np.sin(nodes)
        dofs[k, :, 2], dofs[k, :, 3] = -radius * np.sin(nodes), radius * np.cos(nodes)
    pressure = 0.02 + np.array([pressure_error(t) for t in times])
    pressure[0] = np.nan
    return Trajectory(nodes, times, dofs, pressure)


def errors_of(step: float, elements: int, p: float = 2.0, q: float = 3.0):
    """E(t) = K_t h^p (1 + t) + K_s n^-q (1 + t / 2) in the radius, half of it in lambda."""
    def radius(t):
        return 0.03 * step**p * (1.0 + t) + 40.0 * elements**-q * (1.0 + 0.5 * t)

    def pressure(t):
        return 1e-3 * step**p * (1.0 + t) + 2.0 * elements**-q * (2.0 - 0.1 * t)
    return radius, pressure


def companions_of(step: float, elements: int, **orders):
    return {"time-1": arc_run(elements, 2 * step, *errors_of(2 * step, elements, **orders)),
            "time-2": arc_run(elements, 4 * step, *errors_of(4 * step, elements, **orders)),
            "space-1": arc_run(elements // 2, 2 * step,
                               *errors_of(2 * step, elements // 2, **orders)),
            "space-2": arc_run(elements // 4, 2 * step,
                               *errors_of(2 * step, elements // 4, **orders))}


def test_richardson_recovers_errors_of_known_order_in_time_and_space():
    """Errors exactly K h^p + K' n^-q: the estimate is the run's error (time part at the
    run's step and mesh, space part at the first companion's step, which here is the same
    spatial error), and the observed orders are p = 2 and q = 3."""
    step, elements = 0.1, 32
    run = arc_run(elements, step, *errors_of(step, elements))
    found = estimate(run, companions_of(step, elements), 2, 2.0)
    radius, pressure = errors_of(step, elements)
    time_part = 0.03 * step**2 * (1.0 + found.shape_times)
    space_part = 40.0 * elements**-3.0 * (1.0 + 0.5 * found.shape_times)
    # the curve distance of sampled Hermite arcs: exact to about 1e-7 of the radius here
    np.testing.assert_allclose(found.shape_time, time_part, rtol=2e-3, atol=1e-8)
    np.testing.assert_allclose(found.shape_space, space_part, rtol=2e-3, atol=1e-8)
    np.testing.assert_allclose(found.shape, time_part + space_part, rtol=2e-3, atol=1e-8)
    t = found.pressure_times
    np.testing.assert_allclose(found.pressure_time, 1e-3 * step**2 * (1.0 + t), rtol=1e-9)
    np.testing.assert_allclose(found.pressure_space, 2.0 * elements**-3.0 * np.abs(2.0 - 0.1 * t),
                               rtol=1e-9)
    assert found.orders["shape_time"] == pytest.approx(2.0, abs=5e-3)
    assert found.orders["shape_space"] == pytest.approx(3.0, abs=5e-3)
    assert found.orders["pressure_time"] == pytest.approx(2.0, abs=1e-9)
    assert found.notes == []
    # the estimate's times are steps of the coarsest companion, within every run
    assert np.all(np.isin(found.pressure_times, companions_of(step, elements)["time-2"].times))


def test_an_order_below_one_is_observed_not_assumed():
    """Backward Euler's order 1 would be assumed; the differences fall as h^0.6 and the
    estimate follows them (Richardson at the observed ratio 2^0.6)."""
    step, elements = 0.1, 32
    run = arc_run(elements, step, *errors_of(step, elements, p=0.6))
    found = estimate(run, companions_of(step, elements, p=0.6), 1, 2.0)
    assert found.orders["shape_time"] == pytest.approx(0.6, abs=5e-3)
    np.testing.assert_allclose(found.shape_time, 0.03 * step**0.6 * (1.0 + found.shape_times),
                               rtol=2e-3)


def test_differences_that_do_not_fall_are_flagged_and_bounded():
    """The coarse companion as close as the fine one (no convergence): the ratio is the
    floor, the estimate 1 / (floor - 1) times the difference, and a note says why."""
    step, elements = 0.1, 32
    run = arc_run(elements, step, *errors_of(step, elements))
    companions = companions_of(step, elements)
    companions["time-2"] = companions["time-1"]  # d2 = 0 < d1
    found = estimate(run, companions, 2, 2.0)
    difference = 0.03 * (0.2**2 - 0.1**2) * (1.0 + found.shape_times)
    np.testing.assert_allclose(found.shape_time, difference / (RATIO_FLOOR - 1.0), rtol=2e-3)
    assert any("shape in time: the differences do not fall" in note for note in found.notes)


def test_written_and_read_back(tmp_path):
    """The group /error_estimate round-trips through a results file."""
    import h5py

    step, elements = 0.1, 32
    found = estimate(arc_run(elements, step, *errors_of(step, elements)),
                     companions_of(step, elements), 2, 2.0)
    found.companions = {"time-1": {"status": "ok"}}
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["layout_version"] = 1
        h5.attrs["scene"] = ""
    write_estimate(path, found)
    back = estimate_from(read_results(path).error_estimate)
    np.testing.assert_array_equal(back.shape, found.shape)
    np.testing.assert_array_equal(back.pressure_times, found.pressure_times)
    assert back.orders == found.orders
    assert back.companions == {"time-1": {"status": "ok"}}
    assert back.max_pressure == found.max_pressure


def test_companions_coarsen_the_step_or_the_tolerance_and_the_mesh():
    scene = load_scene("pancake")
    overrides = companion_overrides(scene)
    assert overrides["time-1"] == ("run.dt=0.88",)
    assert overrides["time-2"] == ("run.dt=1.76",)
    assert overrides["space-1"] == ("run.dt=0.88", "geometry.elements=32",
                                    "fluid.inlet_panels=6")
    assert overrides["space-2"] == ("run.dt=0.88", "geometry.elements=16",
                                    "fluid.inlet_panels=3")
    assert time_factor(scene) == 2.0
    adaptive = load_scene("pancake", ["run.time_tolerance=1e-5",
                                      "run.pressure_tolerance=0.01"])
    assert time_factor(adaptive) == 4.0
    assert companion_overrides(adaptive)["time-2"] == ("run.time_tolerance=0.00016",
                                                       "run.pressure_tolerance=0.16")
    uniform = companion_overrides(load_scene("arc-uniform"))  # no inlet panels
    assert uniform["space-2"] == ("run.dt=10.0", "geometry.elements=8")
    assert math.isclose(time_factor(load_scene("arc-uniform")), 2.0)


def test_companions_refuse_what_they_cannot_compare():
    with pytest.raises(ValueError, match="geometry.elements >= 8"):
        companion_overrides(load_scene("arc-uniform", ["geometry.elements=6"]))
    with pytest.raises(ValueError, match="dofs and pressure: add them to output.fields"):
        companion_overrides(load_scene("arc-uniform", ['output.fields=["X"]']))


def test_a_failed_coarsest_companion_leaves_a_bounded_estimate_and_a_note():
    """The quarter mesh may be too coarse to run (grading limits): the space part is then
    1 / (floor - 1) times the difference to the half mesh, and the note says so."""
    step, elements = 0.1, 32
    run = arc_run(elements, step, *errors_of(step, elements))
    companions = companions_of(step, elements)
    del companions["space-2"]
    found = estimate(run, companions, 2, 2.0)
    difference = 40.0 * (16.0**-3.0 - 32.0**-3.0) * (1.0 + 0.5 * found.shape_times)
    np.testing.assert_allclose(found.shape_space, difference / (RATIO_FLOOR - 1.0), rtol=2e-3)
    assert found.orders["shape_time"] == pytest.approx(2.0, abs=5e-3)  # time unaffected
    assert "shape in space: no coarsest companion" in " ".join(found.notes)
