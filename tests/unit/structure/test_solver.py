"""Newton solver and time step: convergence order, volume constraint, closed-form equilibria.

Closed-form equilibrium of the `arc` (used below). The reference is a circular arc of
radius R0 through hinges a chord c apart, parametrised by arc length s in [0, L0]. With
zero traction, zero bending (d = 0) and the multiplier lambda as the only load, the strong
form of the membrane equation is -D(f(nu) Dx) = lambda J Dx, i.e. lambda n |Dx| with the
outward normal n. A circular arc of radius R through the same hinges with uniform stretch
nu, x(s) = x_c + R (cos phi, sin phi), phi = pi + beta + nu s / R, sin beta = c / (2R),
has D2x = -(nu^2 / R) n, so it solves the equation with constant tension
N(nu) = f(nu) nu = lambda R (Laplace's law):

    string:          N = c (nu - 1)
    kirchhoff-love:  N = (c/2) (nu^2 - 1) nu.

The hinges fix the chord, the length is R (2 pi - 2 beta) = nu L0, and the enclosed area is
A(R) = pi R^2 - (R^2/2)(2 beta - sin 2 beta), increasing in R: a target volume V fixes R,
then nu, then lambda = N(nu) / R. The slopes at the hinges are free, which is the natural
condition of the string with d = 0. With d > 0 the bending adds d nu^4 / R^3 to the
pressure in the interior but also imposes zero moment (D2x = 0) at the hinges, which the
circle violates: a boundary layer of width ~ sqrt(d / N) appears and the arc is no longer
an exact solution, so the comparison uses d = 0 (the taut arc is stable without bending).
"""

import numpy as np
import pytest
from finite_differences import fd_jacobian, relative_error, step_residual
from scipy.optimize import brentq
from step_problems import random_dynamic_step

from structure_node.config import GeometrySettings, StructureSettings
from structure_node.geometry import arc_curve, reference_curve
from structure_node.solver import VOLUME_TOLERANCE, StructureSolver, StructureState

RADIUS, CHORD = 1.0, 1.0


def exact_arc(R, model, reference_length, stiffness=1.0):
    """Stretch, pressure, area and hinge half-angle of the inflated arc of radius R."""
    beta = np.arcsin(CHORD / (2 * R))
    stretch = R * (2 * np.pi - 2 * beta) / reference_length
    if model == "string":
        tension = stiffness * (stretch - 1)
    else:
        tension = 0.5 * stiffness * (stretch**2 - 1) * stretch
    area = np.pi * R**2 - 0.5 * R**2 * (2 * beta - np.sin(2 * beta))
    return stretch, tension / R, area, beta


def solve_arc(model, elements, R):
    """Quasi-static solve to the area of the radius-R arc, Newton started from the
    Hermite interpolant of that arc; returns the solver result and the exact data."""
    curve = arc_curve(RADIUS, CHORD, elements)
    stretch, pressure, area, beta = exact_arc(R, model, curve.length)
    centre = -np.sqrt(RADIUS**2 - CHORD**2 / 4) + np.sqrt(R**2 - CHORD**2 / 4)
    phi = np.pi + beta + stretch * curve.node_parameters / R
    positions = np.stack([centre + R * np.cos(phi), R * np.sin(phi)], axis=1)
    slopes = stretch * np.stack([-np.sin(phi), np.cos(phi)], axis=1)
    solver = StructureSolver(curve, StructureSettings(model=model, inertia=False, bending=0.0))
    dofs = np.hstack([positions, slopes]).ravel()
    result = solver.step(StructureState(dofs, np.zeros_like(dofs), 0.0, 0.0), 1.0, None, area)
    assert result.status == "ok", result.message
    return result, positions, pressure


@pytest.mark.parametrize("model", ["string", "kirchhoff-love"])
def test_arc_equilibrium_converges_to_closed_form(model):
    """Positions converge at O(h^4) (cubic Hermite); the pressure, a smooth functional of
    the solution, superconverges at O(h^6)."""
    position_errors, pressure_errors = [], []
    for elements in (8, 16, 32):
        result, positions, pressure = solve_arc(model, elements, R=1.3)
        nodal = result.state.dofs.reshape(-1, 4)[:, :2]
        position_errors.append(np.max(np.abs(nodal - positions)))
        pressure_errors.append(abs(result.state.pressure - pressure) / pressure)
    position_rates = np.log2(np.array(position_errors[:-1]) / position_errors[1:])
    pressure_rates = np.log2(np.array(pressure_errors[:-1]) / pressure_errors[1:])
    assert np.all(position_rates > 3.8), position_rates
    assert np.all(pressure_rates > 5.5), pressure_rates
    assert pressure_errors[-1] < 1e-8


def test_small_strain_limit_of_the_two_models():
    """At the same volume (same R, same stretch nu = 1 + eps) the pressures are
    lambda_s = c eps / R and lambda_k = (c/2)(nu^2 - 1) nu / R, so
    (lambda_k - lambda_s) R / (c eps^2) = (nu - 1)(nu + 2) / (2 eps) = (3 + eps) / 2:
    the models agree to first order in the strain and differ at second order by 3/2."""
    reference_length = arc_curve(RADIUS, CHORD, 4).length
    relative_differences = []
    for eps in (1e-2, 5e-3, 2.5e-3):
        R = brentq(lambda R, e=eps: exact_arc(R, "string", reference_length)[0] - 1 - e,
                   0.6, 5.0)
        pressure = {model: solve_arc(model, 32, R)[0].state.pressure
                    for model in ("string", "kirchhoff-love")}
        difference = pressure["kirchhoff-love"] - pressure["string"]
        assert pressure["string"] * R / eps == pytest.approx(1.0, abs=1e-6)
        assert difference * R / eps**2 == pytest.approx((3 + eps) / 2, abs=1e-5)
        relative_differences.append(difference / pressure["string"])
    # first-order agreement: the relative difference halves with the strain
    ratios = np.array(relative_differences[:-1]) / relative_differences[1:]
    np.testing.assert_allclose(ratios, 2.0, rtol=5e-3)


def _pancake_solver(**structure):
    geometry = GeometrySettings(elements=32, w=3.0, grading=0.0, hinge_refinement=0)
    return StructureSolver(reference_curve(geometry), StructureSettings(**structure))


@pytest.mark.parametrize("model", ["string", "kirchhoff-love"])
def test_newton_converges_quadratically(model):
    """A taut inflated pancake, one dynamic step with traction: the error measure
    r_k = max(relative residual, relative volume error) obeys r_{k+1} <= C r_k^2. The
    residual mixes positions, slopes and the multiplier, so C reflects their scaling
    (observed up to ~100); a linearly converging iteration would give r_{k+1}/r_k^2 ~ 1/r_k,
    i.e. above 1e4 at the last iterates."""
    solver = _pancake_solver(model=model)
    state = solver.initial_state(0.0)
    volume = solver.volume(state.dofs)
    for _ in range(6):
        result = solver.step(state, 1.0, None, volume * 1.08)
        state, volume = result.state, result.volume
    rng = np.random.default_rng(3)
    traction = 1e-3 * rng.standard_normal((solver.mesh.n_nodes, 2))
    result = solver.step(state, 0.5, traction, volume * 1.02)
    assert result.status == "ok", result.message
    errors = np.array([max(h) for h in result.history])
    assert errors[-1] < 1e-10
    asymptotic = (errors[:-1] < 5e-2) & (errors[1:] > 1e-15)
    assert asymptotic.sum() >= 3, errors
    ratios = errors[1:][asymptotic] / errors[:-1][asymptotic] ** 2
    assert np.all(ratios < 1e3), (errors, ratios)


def test_volume_constraint_after_every_step():
    solver = _pancake_solver(model="string")
    state = solver.initial_state(0.0)
    start = solver.volume(state.dofs)
    for k in range(1, 16):
        target = start * (1 + 0.03 * k)
        result = solver.step(state, 0.44, None, target)
        assert result.status == "ok", result.message
        state = result.state
        assert abs(solver.volume(state.dofs) - target) <= 1e-10 * target
        assert abs(result.volume - target) <= VOLUME_TOLERANCE * target
        assert np.all(np.isfinite(state.dofs)) and np.isfinite(state.pressure)
    assert state.pressure > 0


def test_fine_mesh_inflation_converges_at_the_round_off_floor():
    """bench/structure.py's 2048-element pancake (w = 9, dt = 0.44, +1.5 % area a step):
    from the fifth step on the force residual is at its round-off floor, whose noise
    defeats the line search's descent test while the volume error is still above
    VOLUME_TOLERANCE; the full Newton step, which meets the volume, is taken."""
    solver = StructureSolver(reference_curve(GeometrySettings(elements=2048)),
                             StructureSettings())
    state = solver.initial_state(0.0)
    target = solver.volume(state.dofs)
    for _ in range(6):
        target *= 1.015
        result = solver.step(state, 0.44, None, target)
        assert result.status == "ok", result.message
        assert abs(result.volume - target) <= VOLUME_TOLERANCE * target
        state = result.state


@pytest.mark.parametrize("elements", [64, 512])
def test_round_off_floor_is_the_residuals_response_to_rounded_positions(elements,
                                                                        monkeypatch):
    """At the accepted iterate of inflation steps (the paper's pancake, uniform pressure),
    the residual of x moved by one ulp per entry, at random, differs from R(x) by less than
    the estimated floor F_r, and by more than a tenth of it: F_r is the round-off level of
    |R| and not, as the estimate before (eps |K|_1 max|x| sqrt(n)), 400 to 2700 times it."""
    from structure_node import solver as solver_module
    from structure_node.kernels import banded

    solver = StructureSolver(reference_curve(GeometrySettings(elements=elements)),
                             StructureSettings())
    problems = []
    evaluate = solver_module.StructureSolver._evaluate

    def recording(self, dofs, pressure, problem):
        problems.append(problem)
        return evaluate(self, dofs, pressure, problem)

    monkeypatch.setattr(solver_module.StructureSolver, "_evaluate", recording)
    state = solver.initial_state(0.0)
    target = solver.volume(state.dofs)
    rng = np.random.default_rng(7)
    for _ in range(6):
        target *= 1.015
        result = solver.step(state, 0.44, None, target)
        assert result.status == "ok", result.message
        state = result.state
        problem = problems[-1]
        at = evaluate(solver, state.dofs, state.pressure, problem)
        band = solver._tangent(state.dofs, at.slopes, state.pressure, problem)
        floor = solver._roundoff_floor(band, state.dofs)
        responses = []
        for _ in range(5):
            nudged = np.nextafter(state.dofs, state.dofs + rng.choice([-1.0, 1.0],
                                                                      state.dofs.shape))
            moved = evaluate(solver, nudged, state.pressure, problem).residual
            responses.append(np.linalg.norm(moved - at.residual))
        response = float(np.median(responses))
        assert response < floor < 10.0 * banded.ROUNDOFF_FACTOR * response


def test_quasi_static_from_slack_state_is_discarded_with_reason():
    solver = _pancake_solver(inertia=False, max_newton_iterations=10)
    state = solver.initial_state(0.0)
    before = state.copy()
    result = solver.step(state, 0.44, None, solver.volume(state.dofs) * 1.01)
    assert result.status == "discard"
    assert "slack" in result.message and "inertia" in result.message
    assert result.state is None
    np.testing.assert_array_equal(state.dofs, before.dofs)


def test_iteration_cap_discards():
    solver = _pancake_solver(max_newton_iterations=1)
    state = solver.initial_state(0.0)
    result = solver.step(state, 0.44, None, solver.volume(state.dofs) * 1.5)
    assert result.status == "discard"
    assert "iteration cap" in result.message and result.newton_iterations == 1


@pytest.mark.parametrize("model", ["string", "kirchhoff-love"])
def test_assembled_step_tangent_against_finite_differences(model):
    """The banded Newton matrix of a dynamic step (membrane + bending + mass / dt^2
    - lambda A'' - traction load tangent, hinge rows and columns removed) is the
    derivative of the step residual R(x, lambda) on the free dofs."""
    solver = _pancake_solver(model=model)
    dofs, pressure, problem = random_dynamic_step(solver, 5, solver.mesh.n_nodes)
    evaluation = solver._evaluate(dofs, pressure, problem)
    tangent = solver.mesh.banded_to_dense(
        solver._tangent(dofs, evaluation.slopes, pressure, problem))
    finite_differences = fd_jacobian(
        lambda free: step_residual(solver, dofs, free, pressure, problem),
        dofs[solver.mesh.free],
    )
    assert relative_error(finite_differences, tangent) < 1e-6
    # the multiplier column: dR/dlambda = -A'(x)
    shifted = solver._evaluate(dofs, pressure + 1e-3, problem).residual
    np.testing.assert_allclose((shifted - evaluation.residual) / 1e-3,
                               -evaluation.area_gradient, atol=1e-9)
