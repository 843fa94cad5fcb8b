"""Exact solutions and observed convergence rates of the traction (fluid_shapes lists the flows).

The error is the max over the nodes of |T - T_exact| relative to max |T_exact|, with both
gauged the same way (mean normal part removed). Observed rates are log2 of successive
error ratios under doubling of the number of panels; on smooth contours the P1
collocation traction converges at second order.
"""

from __future__ import annotations

import numpy as np
import pytest
from fluid_shapes import (
    ellipse,
    gauged,
    pancake_wall,
    potential_traction,
    rates,
    stokes_traction,
)

from fluid_node import load_model
from fluid_node.models import StepRejected, inlet_contour, inlet_fractions
from fluid_node.models.stokes import panel_ends
from fluid_node.panels import Panels

MU = 0.2
REFINEMENTS = (64, 128, 256, 512)


def _stokes_flows():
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
def test_stokes_rigid_motion_gives_zero_traction_and_the_pressure_level_is_gauged(contour):
    model = load_model("stokes", {"viscosity": MU})
    polygon = ellipse(96, *CONTOURS[contour])
    velocity = np.array([0.7, -1.3]) + 0.9 * np.column_stack((-polygon[:, 1], polygon[:, 0]))
    assert np.abs(model.traction_on_closed_contour(polygon, velocity)).max() < 1e-12
    # The quadratic flow has a pressure p = 2 mu x + p0 for any level p0: the model's
    # traction is the gauged one (removing the mean normal part again changes nothing,
    # so any p0 added to it is taken out) and exerts no net force on the fluid.
    velocity, _ = _stokes_flows()["quadratic"]
    traction = model.traction_on_closed_contour(polygon, velocity(polygon))
    scale = np.abs(traction).max()
    assert scale > 0.1 * MU
    normals = Panels.from_polygon(polygon).node_normals
    for p0 in (0.0, 3.0, -50.0):
        assert np.abs(gauged(polygon, traction + p0 * normals) - traction).max() < 1e-12 * (
            scale + abs(p0)
        )
    weights = Panels.from_polygon(polygon).node_weights
    assert np.abs(weights @ traction).max() < 1e-12 * scale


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


def _inlet_panels(wall):
    """Inlet panels about as long as the mean wall panel (at least 4)."""
    return max(4, round(R / float(np.mean(np.hypot(*np.diff(wall, axis=0).T)))))


def _closed(wall, velocity=None, flux=FLUX, panel_flux=None):
    """inlet_contour with equal inlet panels about as long as the wall's."""
    velocity = 0 * wall if velocity is None else velocity
    return inlet_contour(wall, velocity, flux, inlet_fractions(_inlet_panels(wall), 0),
                         panel_flux)


def _model(model_name, wall):
    viscosity = {"viscosity": MU} if model_name == "stokes" else {}  # stokes' key only
    return load_model(model_name, {**viscosity, "inlet_panels": _inlet_panels(wall),
                                   "inlet_refinement": 0})


def exact_panel_flux(wall, velocity):
    """int u . n over every straight wall panel (3-point Gauss: exact for quadratic u)."""
    points, weights = np.polynomial.legendre.leggauss(3)
    start, edge = wall[:-1], np.diff(wall, axis=0)
    flux = 0.0
    for point, weight in zip(0.5 * (points + 1.0), 0.5 * weights, strict=True):
        u = velocity(start + point * edge)
        flux = flux + weight * (u[:, 0] * edge[:, 1] - u[:, 1] * edge[:, 0])
    return flux


def _pancake_case(model_name: str, elements_per_unit: float):
    """Wall traction from ``solve`` (with the exact panel fluxes) and the exact gauged
    traction on the closed boundary."""
    wall = pancake_wall(elements_per_unit)
    model = _model(model_name, wall)
    if model_name == "stokes":

        def velocity(p):
            return np.column_stack((A * (R**2 / 4 - p[:, 1] ** 2), 0 * p[:, 0]))
    else:
        c = R**2 / 4 - X_INLET**2

        def velocity(p):
            x, y = p.T
            return A * np.column_stack((c - y**2 + x**2, -2 * x * y))

    traction = model.solve(wall, velocity(wall), {"flux": FLUX},
                           panel_flux=exact_panel_flux(wall, velocity))
    closed = _closed(wall)[0].nodes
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
        # 1.7, not 1.8: with the exact panel fluxes every error is lower than with the
        # P1 nodal flux alone (0.034, 0.0054, 0.0016 against 0.043, 0.0074, 0.0021 at
        # 8, 16, 32 per unit) but the finest pair gains least: rates 2.67, 1.79 against
        # 2.55, 1.84 (measured).
        assert np.all(rates(smooth_errors)[1:] >= 1.7), smooth_errors
        assert np.all(rates(errors)[1:] >= 0.9), errors
    assert smooth_errors[-1] < 3e-3
    # The panel fluxes carry the inflow exactly: no correction is left to make.
    assert np.max(mismatch) < 1e-10, mismatch


def _poiseuille(wall):
    return np.column_stack((A * (R**2 / 4 - wall[:, 1] ** 2), 0 * wall[:, 0]))


def _inlet_profile(panels, wall):
    """Q sigma / (h sum sigma) along +x at the inlet nodes: exactly Q in the P1 flux."""
    y = panels.nodes[len(wall) :, 1]
    sigma = 4 * (y + R / 2) * (R / 2 - y) / R**2
    m = len(y) + 1
    return FLUX * sigma / ((R / m) * sigma.sum()), sigma, m


def _reversed_wall_velocity(wall, ratio=-123.0):
    """Poiseuille plus a normal motion alternating in/out node by node with an inward bias,
    scaled so that the wall's P1 flux is ``ratio`` Q (like the first inflation step of the
    paper's case, where the Hermite curve grows between nodes that move in)."""
    panels = _closed(wall, flux=0.0)[0]
    normals = panels.node_normals[: len(wall)]
    weights = np.einsum("ij,ij->i", panels.normal_weights[: len(wall)], normals)
    wiggle = np.where(np.arange(len(wall)) % 2 == 0, 1.0, -1.0)
    wiggle[[0, -1]] = 0.0
    base = _poiseuille(wall)
    flux_base = panels.normal_flux(np.concatenate((base, np.zeros((panels.n - len(wall), 2)))))
    bias = (ratio * FLUX - flux_base - np.dot(wiggle, weights) * 0.2) / weights[1:-1].sum()
    normal_speed = 0.2 * wiggle + np.where(wiggle != 0, bias, 0.0)
    return base + normal_speed[:, None] * normals


@pytest.mark.parametrize("kind", ["poiseuille", "reversed", "rest"])
def test_inlet_carries_exactly_q_and_the_wall_closes_the_balance(kind):
    """The inlet velocity depends on Q alone (never reversed by the wall's P1 flux); the
    uniform normal correction u_c n_i at the interior wall nodes makes the total P1 flux
    vanish to round-off, with u_c = (Q - F_wall) / sum_i m_i . n_i."""
    wall = pancake_wall(6)
    velocity = {
        "poiseuille": _poiseuille(wall),
        "reversed": _reversed_wall_velocity(wall),
        "rest": 0 * wall,
    }[kind]
    panels, closed_velocity, _, diagnostics = _closed(wall, velocity)
    n = len(wall)
    expected, sigma, m = _inlet_profile(panels, wall)
    inlet = closed_velocity[n:]
    assert inlet[:, 0] == pytest.approx(expected, rel=1e-12)  # inward = +x
    assert np.abs(inlet[:, 1]).max() < 1e-15
    # the nominal Q sigma / (2 r / 3) up to the trapezoid rule's factor 1 / (1 - 1/m^2)
    assert expected == pytest.approx(FLUX * sigma / (2 * R / 3) / (1 - 1 / m**2), rel=1e-12)
    assert diagnostics["inlet_amplitude"] == pytest.approx(expected.max() / sigma.max())
    # the corrected total flux is zero to round-off
    scale = FLUX + panels.absolute_normal_flux(closed_velocity)
    assert abs(panels.normal_flux(closed_velocity)) < 1e-14 * scale
    # the correction: uniform along the nodal normals, interior wall nodes only
    normals = panels.node_normals[1 : n - 1]
    unit_flux = np.sum(panels.normal_weights[1 : n - 1] * normals)
    correction = (FLUX - diagnostics["wall_flux"]) / unit_flux
    assert diagnostics["wall_correction"] == pytest.approx(correction, rel=1e-12)
    added = closed_velocity[:n] - velocity
    assert np.abs(added[[0, -1]]).max() == 0.0
    assert np.abs(added[1:-1] - correction * normals).max() <= 1e-15 * np.abs(closed_velocity).max()
    # the mismatch diagnostic: relative to the inflow Q
    assert diagnostics["flux_mismatch"] == pytest.approx(
        abs(diagnostics["wall_flux"] - FLUX) / FLUX, rel=1e-12
    )
    assert diagnostics["inlet_panels"] == m >= 4
    if kind == "reversed":
        assert diagnostics["wall_flux"] / FLUX == pytest.approx(-123.0)
        assert diagnostics["flux_mismatch"] == pytest.approx(124.0)


def test_compatible_wall_velocity_gets_no_correction():
    """Wall velocities whose P1 flux is already Q (the corrected ones fed back) are kept."""
    wall = pancake_wall(6)
    for velocity in (_poiseuille(wall), _reversed_wall_velocity(wall)):
        _, corrected, _, first = _closed(wall, velocity)
        _, again, _, second = _closed(wall, corrected[: len(wall)])
        assert abs(first["wall_correction"]) > 0
        assert abs(second["wall_correction"]) <= 1e-14 * np.abs(velocity).max()
        assert second["flux_mismatch"] < 1e-12
        assert np.abs(again - corrected).max() <= 1e-15 * np.abs(velocity).max()


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
def test_reversed_wall_flux_is_rejected_and_the_panel_fluxes_restore_it(model_name):
    """Nodes whose P1 flux is -123 Q (the paper's first step sampled at the nodes): the
    data contradict the inflow and are rejected. The membrane's panel fluxes (here any
    that sum to Q) carry the motion between the nodes: solved, the inlet keeps Q and no
    correction is needed."""
    wall = pancake_wall(6)
    model = _model(model_name, wall)
    velocity = _reversed_wall_velocity(wall)
    with pytest.raises(StepRejected, match="relative mismatch 1.240e\\+02"):
        model.solve(wall, velocity, {"flux": FLUX})
    panel_flux = np.full(len(wall) - 1, FLUX / (len(wall) - 1))
    traction = model.solve(wall, velocity, {"flux": FLUX}, panel_flux=panel_flux)
    diagnostics = model.last_diagnostics
    assert np.all(np.isfinite(traction)) and traction.shape == wall.shape
    assert diagnostics["wall_flux"] == pytest.approx(FLUX, rel=1e-12)
    assert diagnostics["flux_mismatch"] < 1e-12
    assert diagnostics["inlet_amplitude"] > 0
    assert abs(diagnostics["wall_correction"]) < 1e-12 * np.abs(velocity).max()


def _hinge_errors(model_name: str, elements_per_unit: float):
    """Errors of the wall-side traction at the two hinges (relative to max |T_exact|).

    The exact wall-side value uses the arc's own outward normal x / r at the hinge and
    the same pressure shift p0 as the gauged exact traction of ``_pancake_case``.
    """
    wall, traction, exact, _ = _pancake_case(model_name, elements_per_unit)
    closed_panels = _closed(wall)[0]
    normals = closed_panels.node_normals
    k = len(wall) // 2  # a smooth wall node, to read off the gauge shift p0
    if model_name == "stokes":

        def raw(p, n):
            x, y = p
            stress = 2 * MU * A * np.array([[x, -y], [-y, x]])
            return -stress @ n
    else:
        c = R**2 / 4 - X_INLET**2

        def raw(p, n):
            x, y = p
            return -0.5 * float(np.sum((A * np.array([c - y**2 + x**2, -2 * x * y])) ** 2)) * n

    p0 = float(np.dot(raw(wall[k], normals[k]) - exact[k], normals[k]))
    errors = []
    for i in (0, -1):
        n_wall = wall[i] / R
        errors.append(np.linalg.norm(traction[i] - (raw(wall[i], n_wall) - p0 * n_wall)))
    return np.array(errors) / np.abs(exact).max()


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
def test_hinge_traction_is_the_wall_side_value_and_converges(model_name):
    """The traction jumps at the hinges (wall normal vs inlet normal): Stokes carries
    double nodes there (a wall-side and an inlet-side value, collocated inside the two
    panels), the potential model takes the wall-side normal and a one-sided derivative.

    Measured (relative to max |T|, at 4/8/16/32/64 elements per unit): Stokes
    0.35, 0.040, 0.015, 0.0081, 0.0041 (first order; the single nodal value before
    was 0.44, 0.20, 0.25, 0.24, 0.25 off the wall-side value); potential 0.067, 2.9e-3,
    5.1e-4, 1.2e-4, 4e-5 (before 0.084, 0.060, 0.051, 0.063, 0.064).
    """
    errors = np.array([_hinge_errors(model_name, e) for e in (8, 16, 32, 64)])
    assert np.allclose(errors[:, 0], errors[:, 1], rtol=1e-6), errors  # the mirror image
    observed = rates(errors[:, 0])
    if model_name == "stokes":
        assert np.all(observed >= 0.8) and errors[-1, 0] < 6e-3, (errors, observed)
    else:
        assert np.all(observed >= 1.5) and errors[-1, 0] < 1e-4, (errors, observed)


def test_stokes_inlet_side_hinge_traction_converges():
    """The inlet-side values of the double nodes approach -sigma n_inlet (n_inlet = -e_x)."""
    errors = []
    for elements_per_unit in (8, 16, 32, 64):
        wall, traction, exact, _ = _pancake_case("stokes", elements_per_unit)
        model = _model("stokes", wall)
        model.solve(wall, _poiseuille(wall), {"flux": FLUX},
                    panel_flux=exact_panel_flux(wall, _poiseuille))
        inlet_side = model.last_split_traction
        normals = _closed(wall)[0].node_normals
        k = len(wall) // 2
        x, y = wall[k]
        p0 = np.dot(-2 * MU * A * np.array([[x, -y], [-y, x]]) @ normals[k] - exact[k], normals[k])
        n_in = np.array([-1.0, 0.0])
        expected = [
            -2 * MU * A * np.array([[x, -y], [-y, x]]) @ n_in - p0 * n_in for x, y in wall[[0, -1]]
        ]
        errors.append(np.linalg.norm(inlet_side - expected, axis=1).max() / np.abs(exact).max())
    assert np.all(rates(errors) >= 0.9) and errors[-1] < 1e-2, errors


def test_stokes_traction_has_zero_mean_normal_part_with_hinges():
    """The gauge row: int f . n ds = 0 over the closed boundary (wall and inlet), with the
    double nodes' inlet-side values on their panels, from the model's own panel values
    (P1 on each panel: h (f_start + f_end) / 2 . n). A row laid out against the order of
    the unknowns (f_x, f_y, then the split g_x, g_y) left -2.3e-4 of the 1.5e-2 of
    int |f . n| ds on the paper's pancake."""
    wall = pancake_wall(16)
    model = _model("stokes", wall)
    captured = {}
    closed_contour = model._closed_contour

    def capture(panels, *args, **kwargs):
        captured["panels"], captured["out"] = panels, closed_contour(panels, *args, **kwargs)
        return captured["out"]

    model._closed_contour = capture
    model.solve(wall, _poiseuille(wall), {"flux": FLUX},
                panel_flux=exact_panel_flux(wall, _poiseuille))
    panels, (_, _, density) = captured["panels"], captured["out"]
    start, end = panel_ends(density)
    normal = 0.5 * panels.lengths * np.einsum("ij,ij->i", start + end, panels.normals)
    assert len(model.last_split_traction) == 2  # the hinges are double nodes
    assert abs(normal.sum()) <= 1e-13 * np.abs(normal).sum(), (normal.sum(),
                                                             np.abs(normal).sum())
