"""Time schemes of the membrane: backward Euler (first order), BDF2 and generalized-alpha
(second order).

The weights are checked on polynomials, Newmark's relations on a cubic; the schemes' orders
on a dynamic inflation of the circular arc by a uniform pressure (16 elements, t = 0..2 with
the inflow ramped over the whole interval), from the differences between runs with halved
steps: at dt = 0.04, 0.02, 0.01, 0.005 backward Euler 3.6e-5, 1.9e-5, 9.5e-6 (orders 0.95,
0.97), BDF2 4.1e-6, 1.1e-6, 2.7e-7 (orders 1.97, 1.99).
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
from structure_node.time_integrators import (
    GeneralizedAlpha,
    RateMemory,
    make_integrator,
    newmark_rate,
    time_derivative_weights,
)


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
    alpha, alpha_orders = _observed_orders("generalized-alpha")
    assert all(0.85 <= order <= 1.15 for order in euler_orders), (euler, euler_orders)
    assert all(order >= 1.85 for order in bdf2_orders), (bdf2, bdf2_orders)
    assert all(order >= 1.85 for order in alpha_orders), (alpha, alpha_orders)
    assert bdf2[-1] < 0.1 * euler[-1] and alpha[-1] < 0.1 * euler[-1]


def test_generalized_alpha_parameters():
    """Chung and Hulbert's: second order (gamma = 1/2 - alpha_m + alpha_f) and
    unconditionally stable (alpha_m <= alpha_f <= 1/2, beta >= 1/4 + (alpha_f - alpha_m)/2);
    rho = 1 is the trapezoidal rule (alpha_m = alpha_f = 1/2, beta = 1/4, gamma = 1/2)."""
    trapezoid = GeneralizedAlpha(1.0)
    assert (trapezoid.alpha_m, trapezoid.alpha_f, trapezoid.beta, trapezoid.gamma) == (
        0.5, 0.5, 0.25, 0.5)
    for rho in (0.0, 0.5, 0.8, 1.0):
        method = GeneralizedAlpha(rho)
        assert method.gamma == pytest.approx(0.5 - method.alpha_m + method.alpha_f)
        assert method.alpha_m <= method.alpha_f <= 0.5
        assert method.beta >= 0.25 + 0.5 * (method.alpha_f - method.alpha_m) - 1e-15


@pytest.mark.parametrize("rho", [0.5, 0.8])
def test_newmarks_rate_of_a_cubic_converges_at_second_order(rho):
    """The rate generalized-alpha gives the fluid (of the target volume, of each panel's
    area) from positions alone: y = t^3 + t over t = 0..1 from the exact rate and
    acceleration at 0; halving dt divides the error of the rate at t = 1 by 4 (measured
    3.98, 4.00 at rho = 0.5; 3.77, 4.00 at rho = 0.8); rho = 1 (the trapezoidal rule) is
    exact on a cubic."""
    method = GeneralizedAlpha(rho)
    errors = []
    for steps in (20, 40, 80):
        dt, rate, acceleration = 1.0 / steps, 1.0, 0.0
        for k in range(steps):
            t = k * dt
            change = (t + dt) ** 3 + (t + dt) - t**3 - t
            rate, acceleration = newmark_rate(change, dt, rate, acceleration, method.beta,
                                              method.gamma)
        errors.append(abs(rate - 4.0))
    orders = [math.log2(a / b) for a, b in zip(errors[:-1], errors[1:], strict=True)]
    assert all(order > 1.85 for order in orders), (errors, orders)
    exact = GeneralizedAlpha(1.0)
    rate, acceleration = 1.0, 0.0
    for k in range(10):
        t = 0.1 * k
        rate, acceleration = newmark_rate((t + 0.1) ** 3 + 0.1 - t**3, 0.1, rate,
                                          acceleration, exact.beta, exact.gamma)
    assert rate == pytest.approx(4.0, abs=1e-12)


@pytest.mark.parametrize("scheme", ["backward-euler", "bdf2", "generalized-alpha"])
def test_the_rate_of_a_constant_volume_dies_out(scheme):
    """After the inflow the target volume is constant: the multistep rates are exactly 0;
    generalized-alpha's Newmark rate decays from the kink as n (-rho)^n, below 1e-12 of the
    rate before it within 150 steps (rho = 0.8)."""
    integrator, memory = make_integrator(scheme, 0.8), RateMemory()
    def volume(t: float) -> float:  # ramps up, then constant from t = 1
        return min(t, 1.0)

    t, dt, rates = 0.0, 0.1, []
    for _ in range(160):
        rate, memory = integrator.volume_flux(volume, t, t + dt, dt, memory)
        rates.append(rate)
        t += dt
    after = [abs(rate) for rate in rates[15:]]
    if scheme == "generalized-alpha":
        assert max(after[-10:]) < 1e-12 and max(after[:3]) > 1e-6
    else:
        assert max(after) == 0.0


@pytest.mark.parametrize("scheme", ["bdf2", "generalized-alpha"])
def test_the_schemes_state_round_trips_through_serialization(scheme):
    """The state one step back (BDF2) or the accelerations and panel rates
    (generalized-alpha) travel with the state: a restart continues the same scheme."""
    component = StructureComponent()
    component.instantiate({"geometry": {"kind": "arc", "elements": 8},
                           "structure": {"time_scheme": scheme}})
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
    np.testing.assert_array_equal(again["panel_flux"], expected["panel_flux"])


@pytest.mark.parametrize("scheme", ["backward-euler", "bdf2", "generalized-alpha"])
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


@pytest.mark.parametrize("scheme", ["bdf2", "generalized-alpha"])
def test_a_run_goes_on_through_both_ends_of_the_inflow_at_small_steps(scheme):
    """Q passes through 0 at t = 0 and at t1 + t2 = 15: with the compatibility measured
    against the gross motion int |U . n| ds where |Q| is round-off of it (below 1e-6 of
    it), a run at a small step crosses both without a
    rejection. Against |Q| alone generalized-alpha's decaying rate of the constant volume
    (1e-12 and less) read round-off as a mismatch of 0.4 and the paper's case stopped at
    t = 333 with dt halved to 4e-4; a 256-element BDF2 run at dt = 0.0275 failed the same
    way at t = 300.025 (mismatch 2.8e5)."""
    from fluid_node.component import FluidComponent

    scene = load_scene(None, [f"structure.time_scheme={scheme}", "geometry.elements=16",
                              "run.t_end=17", "run.dt=0.05", "inflow.t1=5", "inflow.t2=10",
                              "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    assert summary.rejected_steps == 0, summary.rejections
    after = [step["flux_mismatch"] for step in recorder.steps if step["time"] > 15.0]
    assert len(after) == 40 and max(after) < 1e-6, max(after)
