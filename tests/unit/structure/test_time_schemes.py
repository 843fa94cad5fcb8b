"""Time schemes of the membrane: backward Euler (first order) and BDF2 (second order).

The weights are checked on polynomials; the schemes' orders on a dynamic inflation of the
circular arc by a uniform pressure (16 elements, t = 0..2 with the inflow ramped over the
whole interval), from the differences between runs with halved steps: at dt = 0.04, 0.02,
0.01, 0.005 backward Euler 3.6e-5, 1.9e-5, 9.5e-6 (orders 0.95, 0.97), BDF2 4.1e-6,
1.1e-6, 2.7e-7 (orders 1.97, 1.99).
"""

import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.analysis.compare import l2_difference
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from structure_node.component import StructureComponent
from structure_node.time_integrators import time_derivative_weights


@pytest.mark.parametrize("previous_dt", [0.3, 0.15, 0.6])
def test_bdf2_weights_differentiate_quadratics_exactly(previous_dt):
    """Variable steps (ratio 1, 2 and 1/2): exact for 1, t and t^2 at t_{n+1}."""
    dt, t1 = 0.3, 2.0
    times = np.array([t1, t1 - dt, t1 - dt - previous_dt])
    weights = np.array(time_derivative_weights("bdf2", dt, previous_dt))
    for power in range(3):
        exact = power * t1 ** (power - 1) if power else 0.0
        assert weights @ times**power == pytest.approx(exact, abs=1e-12)


def test_backward_euler_weights_and_the_bdf2_start():
    assert time_derivative_weights("backward-euler", 0.5, 0.5) == (2.0, -2.0, 0.0)
    # without a previous step BDF2 starts with backward Euler
    assert time_derivative_weights("bdf2", 0.5, 0.0) == (2.0, -2.0, 0.0)
    assert time_derivative_weights("bdf2", 0.5, 0.5) == pytest.approx((3.0, -4.0, 1.0))


def _final_membrane(scheme: str, dt: float):
    scene = load_scene("arc-uniform", [f"structure.time_scheme={scheme}", f"run.dt={dt}",
                                       "run.t_end=2.0", "inflow.t1=2.0", "inflow.t2=2.0",
                                       "geometry.elements=16", "geometry.hinge_refinement=0",
                                       "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), None, recorder)
    assert summary.status == "ok", summary.message
    return recorder.steps[-1]["dofs"]


def _observed_orders(scheme: str):
    from structure_node.geometry import arc_curve

    nodes = arc_curve(1.0, 1.0, 16).node_parameters
    finals = [_final_membrane(scheme, dt) for dt in (0.04, 0.02, 0.01, 0.005)]
    differences = [l2_difference(nodes, a, nodes, b)
                   for a, b in zip(finals[:-1], finals[1:], strict=True)]
    return differences, [math.log2(a / b)
                         for a, b in zip(differences[:-1], differences[1:], strict=True)]


def test_observed_orders_in_time():
    euler, euler_orders = _observed_orders("backward-euler")
    bdf2, bdf2_orders = _observed_orders("bdf2")
    assert all(0.85 <= order <= 1.15 for order in euler_orders), (euler, euler_orders)
    assert all(order >= 1.85 for order in bdf2_orders), (bdf2, bdf2_orders)
    assert bdf2[-1] < 0.1 * euler[-1]


def test_bdf2_state_round_trips_through_serialization():
    """The state one step back travels with the state (a restart continues with BDF2)."""
    component = StructureComponent()
    component.instantiate({"geometry": {"kind": "arc", "elements": 8},
                           "structure": {"time_scheme": "bdf2"}})
    init = component.initialize(0.0)
    for step in range(2):
        target = init["volume"] * (1.01 + 0.01 * step)
        out = component.do_step(0.1 * step, 0.1, {"target_volume": target})
        assert out["status"] == "ok", out["message"]
    data = component.serialize_state()
    expected = component.do_step(0.2, 0.1, {"target_volume": init["volume"] * 1.03})
    component.deserialize_state(data)
    again = component.do_step(0.2, 0.1, {"target_volume": init["volume"] * 1.03})
    np.testing.assert_array_equal(again["dofs"], expected["dofs"])
    np.testing.assert_array_equal(again["U"], expected["U"])


@pytest.mark.parametrize("scheme", ["backward-euler", "bdf2"])
def test_the_fluid_sees_the_inflow_exactly_with_either_scheme(scheme):
    """Coupled Stokes steps (a short pancake): the panel fluxes sum to the coordinator's
    flux Q (for BDF2 its three-point derivative of the target volumes) to round-off, so
    no wall correction is needed. Measured: at most 5.6e-9 (the first step, where Q is
    smallest); without the BDF2 term of the panel fluxes 2.8e-2 from the second step on."""
    from fluid_node.component import FluidComponent

    scene = load_scene(None, [f"structure.time_scheme={scheme}", "geometry.w=2.0",
                              "geometry.elements=24", "geometry.hinge_refinement=4",
                              "run.t_end=4.4", "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    mismatch = [step["flux_mismatch"] for step in recorder.steps]
    assert len(mismatch) == 10 and max(mismatch) < 1e-7, mismatch


def test_bdf2_runs_through_the_end_of_the_inflow():
    """Once the target volume is constant, BDF2's flux is exactly zero (written in
    differences): the plain three-term sum left 1e-14, the fluid measured its wall flux
    against that and every step after the inflow failed (a coarse pancake, the inflow
    over t = 0..15, failed at t = 15.84 before)."""
    from fluid_node.component import FluidComponent

    scene = load_scene(None, ["structure.time_scheme=bdf2", "geometry.elements=16",
                              "run.t_end=20", "inflow.t1=5", "inflow.t2=10",
                              "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    # (measured: one rejection, at t = 6.16 in the violent inflation, none after it)
    assert all(rejection["time"] < 15.0 for rejection in summary.rejections)
    after = [step for step in recorder.steps if step["time"] > 15.0]
    # measured: 2.4e-9 at most, 1e-14 once the volume is constant
    assert len(after) == 12 and max(step["flux_mismatch"] for step in after) < 1e-7
