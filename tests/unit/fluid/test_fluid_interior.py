"""Velocity and pressure inside the enclosure from the representation formulas
(docs/design.md#interior-flow): convergence to exact flows, accuracy next to the wall,
consistency with the wall data on the pancake, points outside, the uniform model."""

from __future__ import annotations

import numpy as np
import pytest
from fluid_shapes import ellipse, pancake_wall, rates

from fluid_node import load_model
from fluid_node.models import inlet_contour
from fluid_node.panels import Panels

MU = 0.2
REFINEMENTS = (64, 128, 256, 512)
SOURCE = np.array([1.6, 0.9])  # outside the ellipse (x/1)^2 + (y/0.5)^2 = 1
FORCE = np.array([0.7, -0.3])
INTERIOR = np.array([[0.1, 0.05], [0.5, -0.2], [-0.7, 0.1], [0.0, -0.4]])
FRACTIONS = (1e-1, 1e-3, 1e-6)  # distances from the wall, in panel lengths


def stokeslet(x):
    """The flow of a Stokeslet at SOURCE: u = (-I log r + r r / r^2) F / (4 pi mu),
    p = r . F / (2 pi r^2), and its stress (exact derivatives)."""
    r = x - SOURCE
    r2 = np.einsum("ij,ij->i", r, r)
    rf = r @ FORCE
    u = (-0.5 * np.log(r2)[:, None] * FORCE + r * (rf / r2)[:, None]) / (4 * np.pi * MU)
    p = rf / (2 * np.pi * r2)
    # d u_i / d x_j = (-F_i r_j + delta_ij rf + r_i F_j - 2 r_i r_j rf / r^2) / r^2 / (4 pi mu)
    eye = np.eye(2)[None]
    grad = (-FORCE[None, :, None] * r[:, None, :] + eye * rf[:, None, None]
            + r[:, :, None] * FORCE[None, None, :]
            - 2 * r[:, :, None] * r[:, None, :] * (rf / r2)[:, None, None]) / (
        r2[:, None, None] * 4 * np.pi * MU)
    stress = -p[:, None, None] * eye + MU * (grad + grad.transpose(0, 2, 1))
    return u, p, stress


def harmonic(x):
    """phi = log |x - SOURCE| + x^2 - y^2 and its gradient."""
    r = x - SOURCE
    r2 = np.einsum("ij,ij->i", r, r)
    phi = 0.5 * np.log(r2) + x[:, 0] ** 2 - x[:, 1] ** 2
    return phi, r / r2[:, None] + np.column_stack((2 * x[:, 0], -2 * x[:, 1]))


def near_wall(polygon, fraction, every=8):
    """Points at ``fraction`` of a panel length inside the midpoints of every n/every-th
    panel."""
    panels = Panels.from_polygon(polygon)
    j = np.arange(0, panels.n, panels.n // every)
    middle = polygon[j] + 0.5 * panels.lengths[j, None] * panels.tangents[j]
    return middle - fraction * panels.lengths[j, None] * panels.normals[j]


def _stokes_errors():
    model = load_model("stokes", {"viscosity": MU})
    errors = {"velocity": [], "pressure": []}
    near = {f: {"velocity": [], "pressure": []} for f in FRACTIONS}
    for n in REFINEMENTS:
        polygon = ellipse(n)
        panels = Panels.from_polygon(polygon)
        u_wall, _, stress = stokeslet(polygon)
        # the models' gauge: zero mean normal traction, f - c n with c = sum f . m / sum n . m
        f = np.einsum("kij,kj->ki", stress, panels.node_normals)
        gauge = np.sum(f * panels.normal_weights) / np.sum(panels.node_normals
                                                            * panels.normal_weights)
        points = np.concatenate([INTERIOR] + [near_wall(polygon, d) for d in FRACTIONS])
        out = model.interior_on_closed_contour(polygon, u_wall, points)
        u, p, _ = stokeslet(points)
        velocity = np.abs(out["velocity"] - u).max(axis=1) / np.abs(u).max()
        pressure = np.abs(out["pressure"] - (p + gauge)) / np.abs(p).max()
        k = len(INTERIOR)
        errors["velocity"].append(velocity[:k].max())
        errors["pressure"].append(pressure[:k].max())
        for index, d in enumerate(FRACTIONS):
            rows = slice(k + 8 * index, k + 8 * (index + 1))
            near[d]["velocity"].append(velocity[rows].max())
            near[d]["pressure"].append(pressure[rows].max())
    return errors, near


def test_stokes_interior_converges_to_a_stokeslet_flow_at_second_order():
    """Exact velocity of a Stokeslet outside the ellipse on its nodes: inside, velocity and
    pressure (in the models' gauge, with its constant) converge at order 2 (measured
    2.00 and 2.00)."""
    errors, _ = _stokes_errors()
    for name in ("velocity", "pressure"):
        assert np.all((rates(errors[name]) > 1.9) & (rates(errors[name]) < 2.1)), (name, errors)
    assert errors["velocity"][-1] < 2e-5 and errors["pressure"][-1] < 1e-5


def test_stokes_interior_is_accurate_next_to_the_wall():
    """1e-3 and 1e-6 of a panel length from the wall, where quadrature fails, the closed
    forms keep the velocity second order with the error of points far away (measured
    1.2e-5 relative at 512 panels) and the pressure first order (measured 2.8e-3 at 512
    panels: the pressure is a derivative of the boundary data, and the polygon's kinks
    are next door)."""
    _, near = _stokes_errors()
    for d in FRACTIONS:
        velocity, pressure = near[d]["velocity"], near[d]["pressure"]
        assert np.all(rates(velocity) > 1.9), (d, velocity)
        assert np.all(rates(pressure) > 0.9), (d, pressure)
        assert velocity[-1] < 3e-5 and pressure[-1] < 5e-3
    # the point at 1e-6 of a panel is no worse than the one at 1e-3
    assert near[1e-6]["velocity"][-1] < 1.1 * near[1e-3]["velocity"][-1]


def test_potential_interior_converges_to_a_harmonic_flow():
    """phi = log|x - x_s| + x^2 - y^2, dphi/dn given: inside, potential (up to its
    constant), velocity and Bernoulli pressure (gauge mean_speed_sq) converge at order 2
    (measured 1.99-2.00); next to the wall (1e-3 and 1e-6 of a panel) the velocity
    converges at order 1 (measured 1.0, 2.7e-3 absolute at 512 panels, |u| about 3)."""
    model = load_model("potential", {})
    errors = {"potential": [], "velocity": [], "pressure": [], "near": []}
    for n in REFINEMENTS:
        polygon = ellipse(n)
        _, u_wall = harmonic(polygon)
        points = np.concatenate([INTERIOR] + [near_wall(polygon, d) for d in FRACTIONS[1:]])
        out = model.interior_on_closed_contour(polygon, u_wall, points)
        phi, u = harmonic(points)
        gauge = model.last_diagnostics["mean_speed_sq"]
        p = -0.5 * (np.einsum("ij,ij->i", u, u) - gauge)
        k = len(INTERIOR)
        shift = out["potential"][:k] - phi[:k]
        errors["potential"].append(np.ptp(shift))
        errors["velocity"].append(np.abs(out["velocity"][:k] - u[:k]).max())
        errors["pressure"].append(np.abs(out["pressure"][:k] - p[:k]).max())
        errors["near"].append(np.abs(out["velocity"][k:] - u[k:]).max())
    for name in ("potential", "velocity", "pressure"):
        assert np.all((rates(errors[name]) > 1.9) & (rates(errors[name]) < 2.1)), (name, errors)
    assert np.all(rates(errors["near"]) > 0.9) and errors["near"][-1] < 4e-3


def test_points_outside_or_on_the_contour_are_nan():
    polygon = ellipse(64)
    _, u_wall = harmonic(polygon)
    points = np.array([[2.0, 0.0], [0.0, 0.6], polygon[5],
                       0.5 * (polygon[7] + polygon[8]), [0.2, 0.1]])
    for name in ("potential", "stokes"):
        out = load_model(name, {}).interior_on_closed_contour(polygon, u_wall, points)
        assert np.isnan(out["pressure"][:4]).all() and np.isnan(out["velocity"][:4]).all()
        assert np.isfinite(out["pressure"][4]) and np.isfinite(out["velocity"][4]).all()


def _pancake(elements_per_unit):
    """Pancake wall with a vertical stretching velocity U = (0, 0.01 y) and the inflow
    that makes the boundary flux vanish (no correction)."""
    X = pancake_wall(elements_per_unit)
    U = np.column_stack((0.0 * X[:, 0], 0.01 * X[:, 1]))
    flux = inlet_contour(X, U, 0.0)[3]["wall_flux"]
    node = int(np.argmin(np.abs(X[:, 0] - 4.5) + np.abs(X[:, 1] + 1 / 3)))  # bottom edge
    h = float(np.hypot(*(X[node + 1] - X[node])))
    points = X[node] + np.array([1e-2, 1e-4, 1e-6])[:, None] * h * np.array([0.0, 1.0])
    return X, U, flux, node, points


def test_stokes_interior_tends_to_the_wall_data_on_the_pancake():
    """Approaching a wall node along the normal, the velocity tends to U there up to the
    consistency multipliers of the bordered system (exactly: the collocation equation
    holds at the node), and the pressure to the wall traction's normal part T . n (the
    same gauge; du_n/dn = 0 on the straight edge for this U), at second order in h.

    Measured for 4, 8, 16 elements per unit length: velocity 7.8e-2, 2.0e-2, 1.5e-2 of
    |U| under the multipliers' bound 0.21, 6.9e-2, 4.0e-2 of |U|, which falls with h;
    pressure 7.1e-4, 1.7e-4, 4.5e-5 relative, observed orders 2.04 and 1.96."""
    velocity_errors, bounds, pressure_errors = [], [], []
    for elements_per_unit in (4, 8, 16):
        X, U, flux, node, points = _pancake(elements_per_unit)
        model = load_model("stokes", {})
        out = model.interior(X, U, {"flux": flux}, points)
        np.testing.assert_array_equal(out["traction"], model.solve(X, U, {"flux": flux}))
        diagnostics = model.last_diagnostics
        speed = np.abs(inlet_contour(X, U, flux)[1]).max()
        bounds.append(2 * (diagnostics["normal_multiplier"]
                           + diagnostics["translation_multiplier"]) * speed)
        velocity_errors.append(np.abs(out["velocity"][-1] - U[node]).max())
        wall_pressure = out["traction"][node] @ np.array([0.0, -1.0])
        pressure_errors.append(abs(out["pressure"][-1] - wall_pressure) / abs(wall_pressure))
    assert np.all(np.array(velocity_errors) < bounds), (velocity_errors, bounds)
    assert np.all(np.diff(bounds) < 0) and np.all(np.diff(velocity_errors) < 0), bounds
    orders = np.log2(np.array(pressure_errors[:-1]) / np.array(pressure_errors[1:]))
    assert np.all((orders > 1.7) & (orders < 2.5)), (pressure_errors, orders)


def test_potential_interior_tends_to_the_wall_data_on_the_pancake():
    """Potential flow slips along the wall: approaching a panel's midpoint, the normal
    velocity tends to U . n, with a first-order error (measured 4.1e-2 and 2.1e-2 of
    U . n for 8 and 16 elements per unit length). (Approaching a node, the normal
    derivative of the P1 potential's double layer grows like h log d: the slope of phi
    jumps there, docs/design.md#interior-flow.) The pressure tends to T . n (measured
    7.8e-4 and 3.4e-4 relative)."""
    normal = np.array([0.0, -1.0])
    errors = []
    for elements_per_unit in (8, 16):
        X, U, flux, node, points = _pancake(elements_per_unit)
        middle = points + 0.5 * (X[node + 1] - X[node])
        model = load_model("potential", {})
        out = model.interior(X, U, {"flux": flux}, middle)
        wall_speed = U[node] @ normal
        errors.append(abs(out["velocity"][-1] @ normal - wall_speed) / abs(wall_speed))
        wall_pressure = 0.5 * (out["traction"][node] + out["traction"][node + 1]) @ normal
        assert abs(out["pressure"][-1] - wall_pressure) < 3e-3 * abs(wall_pressure)
    assert errors[0] < 0.05 and 1.8 < errors[0] / errors[1] < 2.2


def test_the_uniform_model_has_no_flow_field():
    X, U, flux, _, points = _pancake(4)
    with pytest.raises(ValueError, match="'uniform' has no flow field"):
        load_model("uniform", {}).interior(X, U, {"flux": flux}, points)


@pytest.mark.parametrize("points", [np.zeros((3, 3)), np.array([[0.0, np.nan]])])
def test_bad_points_are_value_errors(points):
    X, U, flux, _, _ = _pancake(4)
    with pytest.raises(ValueError, match="points must"):
        load_model("stokes", {}).interior(X, U, {"flux": flux}, points)


def test_the_fluid_component_offers_the_flow_field():
    """FluidComponent.flow_field: the model's interior evaluation with do_step's input
    checks, plus the points; the traction is the one do_step returns."""
    from fluid_node.component import FluidComponent

    X, U, flux, node, points = _pancake(4)
    component = FluidComponent()
    component.instantiate({"fluid": {"model": "stokes"}})
    inputs = {"X": X, "U": U, "flux": flux}
    field = component.flow_field({**inputs, "points": points})
    expected = load_model("stokes", {}).interior(X, U, {"flux": flux}, points)
    np.testing.assert_array_equal(field["velocity"], expected["velocity"])
    np.testing.assert_array_equal(field["pressure"], expected["pressure"])
    stepped = component.do_step(0.0, 1.0, inputs)
    np.testing.assert_array_equal(field["traction"], stepped["traction"])
    assert "normal_multiplier" in field["diagnostics"]
    with pytest.raises(ValueError, match="missing key 'points'"):
        component.flow_field(inputs)
    with pytest.raises(ValueError, match="X and U must have the same shape"):
        component.flow_field({**inputs, "U": U[:-1], "points": points})
    component.instantiate({"fluid": {"model": "uniform"}})
    with pytest.raises(ValueError, match="no flow field"):
        component.flow_field({**inputs, "points": points})
