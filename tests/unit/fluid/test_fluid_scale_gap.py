"""Scale robustness (log-capacity degeneracy) and thin gaps.

For this Stokeslet normalisation, S = (-I log r + r r / r^2) / (4 pi mu), the single
layer of a uniform density e on a circle of radius R is
(R / (4 mu)) (1 - 2 log R) e: the plain V_s is singular at R = e^{1/2}. The bordered
system (zero net force on the fluid, translation multiplier) must not notice.
"""

from __future__ import annotations

import numpy as np
import pytest
from fluid_shapes import ellipse, potential_traction, stadium, stokes_traction
from scipy.optimize import minimize_scalar

from fluid_node import load_model
from fluid_node.operators import stokes_operators
from fluid_node.panels import Panels

MU = 0.2
CRITICAL_RADIUS = np.exp(0.5)
SCALES = np.concatenate((np.geomspace(0.05, 20.0, 33), [CRITICAL_RADIUS, 1.0]))


def _plain_single_layer(radius: float, n: int = 64) -> np.ndarray:
    return stokes_operators(Panels.from_polygon(radius * ellipse(n, 1.0, 1.0)), MU)[0]


def _translation_response(radius: float) -> float:
    """|V_s e| / (|e| |V_s|) for a uniform density e: zero where the log term cancels."""
    single = _plain_single_layer(radius)
    uniform = np.repeat([1.0, 0.0], len(single) // 2)
    return np.linalg.norm(single @ uniform) / np.linalg.norm(uniform) / np.linalg.norm(single, 2)


def _critical_radius() -> float:
    return minimize_scalar(
        _translation_response, bounds=(1.3, 2.0), method="bounded", options={"xatol": 1e-12}
    ).x


def test_plain_single_layer_is_singular_at_the_capacity_scale():
    critical = _critical_radius()
    assert critical == pytest.approx(CRITICAL_RADIUS, rel=1e-2)

    def second_smallest(radius):
        values = np.linalg.svd(_plain_single_layer(radius), compute_uv=False)
        return values[-2] / values[0]

    # The two translation modes collapse (the normal mode is the smallest everywhere).
    assert second_smallest(critical) < 1e-6 < 1e-2 < second_smallest(1.0)


def _stokes_error(scale: float, radius_critical: float | None = None) -> float:
    """Relative traction error of u = (x, -y) + (y^2, 0)/scale on a scaled ellipse.

    The velocity is O(scale) and its gradient O(1): the exact traction has the same size
    at every scale, sigma = mu [[2, 2y/scale], [2y/scale, -2]] - p I, p = 2 mu x / scale.
    """
    polygon = scale * ellipse(64, 1.0, 0.6, start=0.2)
    x, y = polygon.T
    velocity = np.column_stack((x + y**2 / scale, -y))
    stress = np.empty((len(x), 2, 2))
    stress[:, 0, 0] = 2 * MU - 2 * MU * x / scale
    stress[:, 1, 1] = -2 * MU - 2 * MU * x / scale
    stress[:, 0, 1] = stress[:, 1, 0] = 2 * MU * y / scale
    traction = load_model("stokes", {"viscosity": MU}).traction_on_closed_contour(polygon, velocity)
    exact = stokes_traction(polygon, stress)
    return np.abs(traction - exact).max() / np.abs(exact).max()


def test_stokes_same_relative_accuracy_at_every_scale():
    errors = np.array([_stokes_error(s) for s in SCALES])
    reference = errors[-1]
    assert 1e-5 < reference < 1e-2
    assert np.abs(errors / reference - 1.0).max() < 1e-6
    # Also on the discrete critical circle of the plain single layer.
    model = load_model("stokes", {"viscosity": MU})
    circle = _critical_radius() * ellipse(64, 1.0, 1.0)
    shear = np.column_stack((circle[:, 1], 0 * circle[:, 0]))
    exact = stokes_traction(circle, np.tile(MU * np.array([[0.0, 1.0], [1.0, 0.0]]), (64, 1, 1)))
    unit = ellipse(64, 1.0, 1.0)
    unit_error = np.abs(
        model.traction_on_closed_contour(unit, np.column_stack((unit[:, 1], 0 * unit[:, 0])))
        - exact
    ).max()
    critical_error = np.abs(model.traction_on_closed_contour(circle, shear) - exact).max()
    assert critical_error == pytest.approx(unit_error, rel=1e-6)


def test_potential_same_relative_accuracy_at_every_scale():
    """u = grad(s phi(x/s)) for phi = x^2 - y^2 + x y + y: the same flow at every scale."""
    model = load_model("potential", {})
    errors = []
    for s in SCALES:
        polygon = s * ellipse(64, 1.0, 0.6, start=0.2)
        x, y = polygon.T / s
        velocity = np.column_stack((2 * x + y, -2 * y + x + 1.0))
        traction = model.traction_on_closed_contour(polygon, velocity)
        exact = potential_traction(polygon, velocity)
        errors.append(np.abs(traction - exact).max() / np.abs(exact).max())
    errors = np.array(errors)
    assert errors[-1] < 3e-2
    assert np.abs(errors / errors[-1] - 1.0).max() < 1e-6


HALF_GAP = 0.005  # stadium of length 1 and gap 0.01: aspect ratio 100


def _gap(n_side: int, n_end: int):
    polygon = stadium(n_side, 1.0, HALF_GAP, n_end)
    panels = Panels.from_polygon(polygon)
    assert panels.lengths.max() <= HALF_GAP * (1 + 1e-9)  # panels at most half the gap
    middle = (polygon[:, 0] > 0.25) & (polygon[:, 0] < 0.75)
    return polygon, middle


def test_thin_gap_sliding_walls():
    """Couette: u = (y, 0), walls sliding in opposite directions, tau = mu on both walls."""
    polygon, middle = _gap(200, 4)
    velocity = np.column_stack((polygon[:, 1], 0 * polygon[:, 0]))
    model = load_model("stokes", {"viscosity": MU})
    traction = model.traction_on_closed_contour(polygon, velocity)
    exact = stokes_traction(
        polygon, np.tile(MU * np.array([[0.0, 1.0], [1.0, 0.0]]), (len(polygon), 1, 1))
    )
    assert np.abs(traction[middle] - exact[middle]).max() < 1e-5 * MU


def test_thin_gap_pressure_driven_flow():
    """Poiseuille through the gap: u = (y^2 - g^2/4, 0), p = 2 mu x, walls at rest.

    The gap flux is fixed by the flow through the end caps, so the caps must resolve it
    (n_end panels); the gap panels themselves are only half a gap long.
    """
    polygon, middle = _gap(200, 48)
    x, y = polygon.T
    velocity = np.column_stack((y**2 - HALF_GAP**2, 0 * x))
    stress = np.zeros((len(x), 2, 2))
    stress[:, 0, 0] = stress[:, 1, 1] = -2 * MU * x
    stress[:, 0, 1] = stress[:, 1, 0] = 2 * MU * y
    model = load_model("stokes", {"viscosity": MU})
    traction = model.traction_on_closed_contour(polygon, velocity)
    exact = stokes_traction(polygon, stress)
    pressure_error = np.abs(traction[middle, 1] - exact[middle, 1]).max()
    shear_error = np.abs(traction[middle, 0] - exact[middle, 0]).max()
    assert pressure_error < 5e-3 * np.abs(exact[middle, 1]).max()
    assert shear_error < 5e-3 * 2 * MU * HALF_GAP  # the wall shear, 200x smaller


def test_thin_gap_potential_flow():
    polygon, middle = _gap(200, 4)
    x, y = polygon.T
    velocity = np.column_stack((2 * x, -2 * y))  # phi = x^2 - y^2
    traction = load_model("potential", {}).traction_on_closed_contour(polygon, velocity)
    exact = potential_traction(polygon, velocity)
    assert np.abs(traction[middle] - exact[middle]).max() < 3e-3 * np.abs(exact[middle]).max()
