"""Full pancake inflation with no traction (the `uniform` fluid), in-process (slow).

w = 9, r = 1/3, 64 elements, dt = 0.44 to t = 500, the paper's inflow schedule theta(t)
with t1 = 100, t2 = 200 (normalised to unit time integral) from the initial area to the
final area (1.05 (L + r))^2 / (4 pi). About 1 s per run on this machine, so it is in the
default run.

Damped breathing: once the inflow stops (t > t1 + t2 = 300) the volume is fixed, the
pressure does no net work and the mechanical energy E = 1/2 v^T M v + int psi(|Dx|) ds +
d/2 |D2x|^2 is only dissipated by backward Euler, so E decreases at every step while the
kinetic energy oscillates (the breathing motion).
"""

import math
import time

import numpy as np
import pytest
from scipy.optimize import brentq

from coordinator.run.inflow import InflowSchedule
from structure_node import forms
from structure_node.component import StructureComponent
from structure_node.hermite import HermiteMesh

T1, T2, T_END, DT = 100.0, 200.0, 500.0, 0.44


def paper_schedule(initial_volume: float) -> InflowSchedule:
    """The paper's inflow (t1, t2) from ``initial_volume`` to the circle+5% area."""
    return InflowSchedule({"t1": T1, "t2": T2, "final_volume": "circle+5%"},
                          {"kind": "pancake", "w": 9.0}, initial_volume)


def run_pancake(model: str = "string") -> dict:
    """Run the inflation through the component API; return the time series."""
    structure = StructureComponent()
    caps = structure.instantiate({"geometry": {"kind": "pancake", "w": 9.0, "elements": 64},
                                  "structure": {"model": model}})
    init = structure.initialize(0.0)
    r, w = 1 / 3, 9.0
    length = 2 * w + 5 / 3 * np.pi * r
    final_volume = (1.05 * (length + r)) ** 2 / (4 * np.pi)
    start_volume = init["volume"]
    schedule = paper_schedule(start_volume)
    traction = np.zeros((caps["n_nodes"], 2))
    times, volumes, pressures, iterations = [0.0], [start_volume], [0.0], []
    dofs, positions = [init["dofs"].ravel()], [init["X"]]
    wall = time.perf_counter()
    t = 0.0
    for k in range(int(np.ceil(T_END / DT - 1e-9))):
        t_next = min((k + 1) * DT, T_END)
        target = schedule.volume(t_next)
        out = structure.do_step(t, t_next - t, {"traction": traction, "target_volume": target})
        assert out["status"] == "ok", (t, out["message"])
        assert np.all(np.isfinite(out["dofs"])) and np.isfinite(out["pressure"])
        assert abs(out["volume"] - target) <= 1e-10 * target
        t = t_next
        times.append(t)
        volumes.append(out["volume"])
        pressures.append(out["pressure"])
        iterations.append(out["newton_iterations"])
        dofs.append(out["dofs"].ravel())
        positions.append(out["X"])
    wall = time.perf_counter() - wall

    mesh = HermiteMesh(init["s"], 6)
    mass = mesh.assemble_sparse(forms.mass_matrix(mesh, 1.0))
    bending = mesh.assemble_sparse(forms.bending_matrix(mesh, 1e-6))
    membrane = forms.MembraneForm(mesh, model, 1.0)
    dofs, times = np.array(dofs), np.array(times)
    velocity = np.diff(dofs, axis=0) / np.diff(times)[:, None]
    kinetic = np.concatenate([[0.0], 0.5 * np.einsum("ni,ni->n", velocity, (mass @ velocity.T).T)])
    potential = np.array([membrane.energy(mesh.interpolate(q)[1]) + 0.5 * q @ (bending @ q)
                          for q in dofs])
    return {"times": times, "volumes": np.array(volumes), "pressures": np.array(pressures),
            "heights": np.ptp(np.array(positions)[:, :, 1], axis=1),
            "iterations": np.array(iterations), "kinetic": kinetic, "potential": potential,
            "final_volume": final_volume, "wall_time": wall}


def circle_radius(area: float, chord: float) -> float:
    """Radius R of the circle whose part cut off by a chord of length ``chord`` (the inlet,
    r) encloses ``area``: pi R^2 - R^2 (theta - sin theta) / 2 = area, with the chord's
    angle theta = 2 asin(chord / 2R)."""

    def enclosed(radius: float) -> float:
        theta = 2.0 * math.asin(chord / (2.0 * radius))
        return math.pi * radius**2 - 0.5 * radius**2 * (theta - math.sin(theta))

    return brentq(lambda radius: enclosed(radius) - area, chord, 100.0)


@pytest.mark.parametrize("model", ["string", "kirchhoff-love"])
def test_pancake_inflation_and_damped_breathing(model):
    """After the inflow the membrane breathes about the uniform pressure's equilibrium, the
    circle of the final area (the chord r cut off): averaged over one breathing period
    (from a kinetic-energy maximum to the next but one: the speed peaks twice a period)
    its height is that circle's diameter 2R. Measured: 6.68 and 6.70 over the whole
    post-inflow time, 0.06 % and 0.21 % off 2R = 6.711 over the period; the breathing's
    amplitude is 8 % of 2R, so second-order effects are about 0.7 %: the tolerance 0.5 %.

    Backward Euler damps an oscillation of angular frequency omega by 1 / (1 + (omega
    dt)^2) in energy per step, so from the first to the last kinetic-energy maximum (n
    steps apart) the maxima fall by (1 + (omega dt)^2)^-n with omega = pi / (their mean
    spacing). Measured: log of the ratio -0.268 (string) and -0.182 (Kirchhoff-Love)
    against -0.241 and -0.165 predicted, 11 % and 10 % more (the other modes are damped
    too, more strongly); the tolerance 25 % of the exponent. No damping (a conserving
    scheme) or a doubled one fail it."""
    run = run_pancake(model)
    times, heights = run["times"], run["heights"]
    assert run["volumes"][-1] == pytest.approx(run["final_volume"], rel=1e-10)
    # inflation: the thickness grows from 2r to the diameter of the inflated circle
    assert heights[0] == pytest.approx(2 / 3, rel=1e-12)
    diameter = 2.0 * circle_radius(run["final_volume"], 1 / 3)
    assert np.all(run["pressures"][times > 250] > 0)
    # breathing: the kinetic energy oscillates (several maxima) ...
    late = times > T1 + T2
    kinetic = run["kinetic"][late]
    peaks = np.flatnonzero((kinetic[1:-1] > kinetic[:-2]) & (kinetic[1:-1] > kinetic[2:])) + 1
    assert len(peaks) >= 3
    peak_times = times[late][peaks]
    period = (peak_times[0] <= times[late]) & (times[late] < peak_times[2])
    assert heights[late][period].mean() == pytest.approx(diameter, rel=5e-3)
    # ... and is damped at backward Euler's rate; the total energy decreases at every step
    omega = math.pi / np.mean(np.diff(peak_times))
    steps_apart = round((peak_times[-1] - peak_times[0]) / DT)
    predicted = -steps_apart * math.log1p((omega * DT) ** 2)
    measured = math.log(kinetic[peaks[-1]] / kinetic[peaks[0]])
    assert measured == pytest.approx(predicted, rel=0.25), (measured, predicted)
    energy = kinetic + run["potential"][late]
    assert np.all(np.diff(energy) < 1e-12 * energy[0])


def _positions_after(quadrature_points: int, steps: int) -> np.ndarray:
    structure = StructureComponent()
    structure.instantiate({"geometry": {"w": 9.0, "elements": 64, "grading": 0.0,
                                        "hinge_refinement": 0},
                           "structure": {"quadrature_points": quadrature_points}})
    schedule = paper_schedule(structure.initialize(0.0)["volume"])
    t = 0.0
    for k in range(steps):
        out = structure.do_step(t, DT, {"target_volume": schedule.volume((k + 1) * DT)})
        t = (k + 1) * DT
    return out["X"]


def test_quadrature_convergence_in_the_floppy_phase():
    """The string integrand 1 - 1/|Dx| is not polynomial: the early inflation (50 steps,
    t = 22) amplifies quadrature errors. 4 Gauss points differ from 12 by ~1e-3, 6 by
    ~1e-6 and 8 by ~1e-9 (docs/design.md#discretisation): 6 points, the default, are the
    cheapest adequate."""
    reference = _positions_after(12, 50)
    error = {q: np.max(np.abs(_positions_after(q, 50) - reference)) for q in (4, 6, 8)}
    assert error[4] > 1e-4
    assert error[6] < 1e-5
    assert error[8] < 1e-8


def test_a_slowed_down_inflation_converges_at_the_round_off_floor():
    """The paper's pancake with a uniform pressure, the inflow slowed down 32 times (dt
    with it): nearly static and taut after the inflow, Newton's residual stagnated at
    1.7e-10 against the tolerance 1e-10, and the run failed at t = 11509 of 16000 before
    the solver accepted a line search without descent within STAGNATION_FACTOR of the
    test. Measured now: 1142 steps, 2 rejected, to the end."""
    from coordinator.run.results import MemoryRecorder
    from coordinator.run.scene import load_scene
    from coordinator.run.timeloop import run_coupled
    from structure_node.component import StructureComponent

    scene = load_scene("pancake-uniform", ["inflow.t1=3200", "inflow.t2=6400",
                                           "run.t_end=16000", "run.dt=14.08",
                                           "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    summary = run_coupled(scene, StructureComponent(), None, recorder)
    assert summary.status == "ok", summary.message
    assert summary.final_time == 16000.0 and summary.rejected_steps <= 5
    final = recorder.steps[-1]
    assert abs(final["volume"] - final["target_volume"]) <= 1e-12 * final["target_volume"]
