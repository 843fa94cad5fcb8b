"""Exact solutions and observed convergence rates of the traction (fluid_shapes lists the flows).

The error is the max over the nodes of |T - T_exact| relative to max |T_exact|, with both
gauged the same way (mean normal part removed). Observed rates are log2 of successive
error ratios under doubling of the number of panels; on smooth contours the P1
collocation traction converges at second order.
"""

from __future__ import annotations

import numpy as np
import pytest
from fluid_shapes import ellipse, pancake_wall, potential_traction, rates, stokes_traction

from fluid_node import load_model
from fluid_node.models import inlet_contour

MU = 0.2
REFINEMENTS = (64, 128, 256, 512)


def _stokes_flows():
    def zero_stress(p):
        return np.zeros((len(p), 2, 2))

    def constant(matrix):
        return lambda p: np.tile(matrix, (len(p), 1, 1))

    def quadratic_stress(p):
        x, y = p.T
        return np.stack(
            [np.stack([-2 * MU * x, 2 * MU * y], -1), np.stack([2 * MU * y, -2 * MU * x], -1)], 1
        )

    return {
        "shear": (
            lambda p: np.column_stack((p[:, 1], 0 * p[:, 0])),
            constant(MU * np.array([[0.0, 1.0], [1.0, 0.0]])),
        ),
        "extension": (
            lambda p: np.column_stack((p[:, 0], -p[:, 1])),
            constant(MU * np.array([[2.0, 0.0], [0.0, -2.0]])),
        ),
        "quadratic": (lambda p: np.column_stack((p[:, 1] ** 2, 0 * p[:, 0])), quadratic_stress),
        "rotation": (lambda p: np.column_stack((-p[:, 1], p[:, 0])), zero_stress),
    }


def _relative_error(traction, exact):
    return np.abs(traction - exact).max() / np.abs(exact).max()


CONTOURS = {"circle": (1.0, 1.0), "ellipse": (1.0, 0.45)}


@pytest.mark.parametrize("contour", list(CONTOURS))
@pytest.mark.parametrize("flow", ["shear", "extension", "quadratic"])
def test_stokes_polynomial_flows_converge_at_second_order(contour, flow):
    velocity, stress = _stokes_flows()[flow]
    model = load_model("stokes", {"viscosity": MU})
    errors = []
    for n in REFINEMENTS:
        polygon = ellipse(n, *CONTOURS[contour], start=0.1)
        traction = model.traction_on_closed_contour(polygon, velocity(polygon))
        errors.append(_relative_error(traction, stokes_traction(polygon, stress(polygon))))
    observed = rates(errors)
    assert errors[-1] < 2e-4
    assert np.all(observed[1:] >= 1.8), (errors, observed)


@pytest.mark.parametrize("contour", list(CONTOURS))
def test_stokes_rigid_motion_and_constant_pressure_give_zero_traction(contour):
    model = load_model("stokes", {"viscosity": MU})
    polygon = ellipse(96, *CONTOURS[contour])
    velocity = np.array([0.7, -1.3]) + 0.9 * np.column_stack((-polygon[:, 1], polygon[:, 0]))
    assert np.abs(model.traction_on_closed_contour(polygon, velocity)).max() < 1e-12
    # A constant pressure p0 (u = 0) exerts p0 n: gauge-free traction zero.
    assert np.all(model.traction_on_closed_contour(polygon, 0 * polygon) == 0.0)


def _harmonic(p):
    """u = grad phi for phi = x^2 - y^2 + (x^3 - 3 x y^2)/2 + y."""
    x, y = p.T
    return np.column_stack((2 * x + 1.5 * (x**2 - y**2), -2 * y - 3 * x * y + 1.0))


@pytest.mark.parametrize("contour", list(CONTOURS))
def test_potential_harmonic_polynomial_converges_at_second_order(contour):
    density = 1.3
    model = load_model("potential", {"density": density})
    errors = []
    for n in REFINEMENTS:
        polygon = ellipse(n, *CONTOURS[contour], start=0.1)
        velocity = _harmonic(polygon)
        traction = model.traction_on_closed_contour(polygon, velocity)
        errors.append(_relative_error(traction, potential_traction(polygon, velocity, density)))
    observed = rates(errors)
    assert errors[-1] < 1e-3
    assert np.all(observed >= 1.8), (errors, observed)


def test_potential_linear_potential_is_a_uniform_pressure():
    """phi = U . x: |grad phi|^2 is constant, a pure pressure: zero gauge-free traction.

    The nodal tangential difference is exact only up to O(h^2) at the polygon's corners.
    """
    model = load_model("potential", {})
    errors = []
    for n in (64, 128, 256):
        polygon = ellipse(n, 1.0, 0.6)
        traction = model.traction_on_closed_contour(polygon, np.tile([1.0, 0.5], (n, 1)))
        errors.append(np.abs(traction).max() / (0.5 * 1.25))
    assert errors[-1] < 3e-4
    assert np.all(rates(errors) >= 1.8)


# --- the pancake with its inlet ------------------------------------------------------------

R = 1.0 / 3.0
X_INLET = -R * np.sqrt(3.0) / 2.0
A = 1.0  # Poiseuille amplitude: u_x = A (r^2/4 - y^2) on the inlet carries Q = A r^3/6
FLUX = A * R**3 / 6.0


def _pancake_case(model_name: str, elements_per_unit: float):
    """Wall traction from ``solve`` and the exact gauged traction on the closed boundary."""
    wall = pancake_wall(elements_per_unit)
    model = load_model(model_name, {"viscosity": MU})
    if model_name == "stokes":

        def velocity(p):
            return np.column_stack((A * (R**2 / 4 - p[:, 1] ** 2), 0 * p[:, 0]))
    else:
        c = R**2 / 4 - X_INLET**2

        def velocity(p):
            x, y = p.T
            return A * np.column_stack((c - y**2 + x**2, -2 * x * y))

    traction = model.solve(wall, velocity(wall), {"flux": FLUX})
    closed = inlet_contour(wall, 0 * wall, FLUX)[0].nodes
    if model_name == "stokes":
        x, y = closed.T
        stress = np.zeros((len(closed), 2, 2))
        stress[:, 0, 0] = stress[:, 1, 1] = 2 * MU * A * x  # -p, p = -2 mu A x
        stress[:, 0, 1] = stress[:, 1, 0] = -2 * MU * A * y
        exact = stokes_traction(closed, stress)
    else:
        exact = potential_traction(closed, velocity(closed))
    return wall, traction, exact[: len(wall)], model.last_diagnostics


def _away_from_kinks(wall, distance):
    """Nodes at least ``distance`` from the hinges and the arc/straight junctions."""
    kinks = np.array([[0.0, -R], [9.0, -R], [9.0, R], [0.0, R], wall[0], wall[-1]])
    gaps = np.linalg.norm(wall[:, None, :] - kinks[None, :, :], axis=2).min(axis=1)
    return gaps >= distance


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
def test_pancake_with_inlet_exact_flow(model_name):
    """Stokes: Poiseuille u = (A (r^2/4 - y^2), 0), p = -2 mu A x; potential: the inlet
    flow of fluid_shapes. Both carry exactly the inlet parabola.

    Measured: potential, second order at all nodes at least 0.25 from the hinges (a
    corner, where the exact traction jumps and the error does not decrease pointwise);
    Stokes, second order also away (0.25) from the curvature jumps arc/straight, where
    it converges at first order.
    """
    errors, smooth_errors, mismatch = [], [], []
    for elements_per_unit in (4, 8, 16, 32):
        wall, traction, exact, diagnostics = _pancake_case(model_name, elements_per_unit)
        error = np.linalg.norm(traction - exact, axis=1) / np.abs(exact).max()
        hinge_gap = np.minimum(*(np.linalg.norm(wall - wall[k], axis=1) for k in (0, -1)))
        errors.append(error[hinge_gap >= 0.25].max())
        smooth_errors.append(error[_away_from_kinks(wall, 0.25)].max())
        mismatch.append(diagnostics["flux_mismatch"])
    if model_name == "potential":
        assert np.all(rates(errors)[1:] >= 1.8), errors
    else:
        assert np.all(rates(smooth_errors)[1:] >= 1.8), smooth_errors
        assert np.all(rates(errors)[1:] >= 0.9), errors
    assert smooth_errors[-1] < 3e-3
    # The wall's P1 flux approaches the inflow (the inlet is rescaled to match it exactly).
    assert mismatch[-1] < 2e-3 and np.all(np.diff(mismatch) < 0)


def test_pancake_inlet_rescaling_closes_the_discrete_flux():
    wall = pancake_wall(6)
    velocity = np.column_stack((A * (R**2 / 4 - wall[:, 1] ** 2), 0 * wall[:, 0]))
    panels, closed_velocity, diagnostics = inlet_contour(wall, velocity, FLUX)
    closed = panels.nodes
    assert abs(panels.normal_flux(closed_velocity)) < 1e-14 * FLUX
    inlet = closed_velocity[len(wall) :]
    assert np.all(inlet[:, 0] > 0) and np.abs(inlet[:, 1]).max() < 1e-15  # along +x
    y = closed[len(wall) :, 1]
    profile = 4 * (y + R / 2) * (R / 2 - y) / R**2
    assert inlet[:, 0] == pytest.approx(diagnostics["inlet_amplitude"] * profile, rel=1e-12)
    # The amplitude makes the inlet's trapezoid flux h sum(sigma) alpha equal the wall's.
    inlet_step = R / (len(y) + 1)
    assert diagnostics["inlet_amplitude"] * inlet_step * profile.sum() == pytest.approx(
        diagnostics["wall_flux"], rel=1e-12
    )
    # Mismatch relative to the larger of the inflow and the wall's gross normal motion.
    gross = panels.absolute_normal_flux(np.concatenate((velocity, 0 * inlet)))
    assert diagnostics["flux_mismatch"] == pytest.approx(
        abs(diagnostics["wall_flux"] - FLUX) / max(gross, FLUX), rel=1e-12
    )
    assert diagnostics["inlet_panels"] >= 4
