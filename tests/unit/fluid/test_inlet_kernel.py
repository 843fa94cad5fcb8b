"""The compiled arithmetic of inlet_contour (fluid_node.kernels.polygon.closed_wall) against
the numpy expressions it replaced (kept here as the reference): the polygon bit for bit,
the velocities, bubbles and diagnostics to round-off (the sums run in node order, numpy's
in its own), and the same errors."""

import numpy as np
import pytest
from fluid_shapes import pancake_wall

from fluid_node.models import StepRejected, inlet_contour, inlet_fractions
from fluid_node.models.inlet import GROSS_MOTION_SHARE
from fluid_node.panels import Panels


def _reference(X, U, flux, fractions, panel_flux=None):
    """inlet_contour's numpy arithmetic before the kernel: P, V, bubble, diagnostics."""
    chord = X[0] - X[-1]
    r = float(np.hypot(*chord))
    m = len(fractions) - 1
    s = r * fractions[1:-1]
    tangent = chord / r
    normal = np.array([tangent[1], -tangent[0]])
    profile = 4.0 * s * (r - s) / r**2
    P = np.concatenate((X, X[-1] + s[:, None] * tangent))
    V = np.concatenate((U, np.zeros((m - 1, 2))))
    panels = Panels.from_polygon(P)
    bubble = np.zeros(panels.n)
    if panel_flux is not None:
        wall = slice(0, len(X) - 1)
        nodal_flux = panels.lengths[wall] * np.einsum(
            "ij,ij->i", panels.normals[wall], 0.5 * (U[:-1] + U[1:]))
        bubble[wall] = (panel_flux - nodal_flux) / panels.lengths[wall]
    wall_flux = panels.normal_flux(V) + float(np.dot(panels.lengths, bubble))
    size = panels.absolute_normal_flux(V)  # the wall's gross motion (the wall nodes' V)
    half_lengths = 0.5 * r * np.diff(fractions)
    amplitude = flux / float(np.dot(profile, half_lengths[:-1] + half_lengths[1:]))
    V[len(X):] = -amplitude * profile[:, None] * normal
    interior = slice(1, len(X) - 1)
    normals = panels.node_normals[interior]
    unit_flux = float(np.einsum("ij,ij->", panels.normal_weights[interior], normals))
    correction = (flux - wall_flux) / unit_flux
    V[interior] += correction * normals
    scale = abs(flux) if abs(flux) > GROSS_MOTION_SHARE * size else size
    mismatch = abs(wall_flux - flux) / scale
    return P, V, bubble, {"flux_mismatch": mismatch, "wall_flux": wall_flux, "inflow": flux,
                          "inlet_amplitude": amplitude, "wall_correction": correction,
                          "inlet_panels": float(m)}


@pytest.mark.parametrize("flux, with_panel_flux, refinement", [
    (0.3, True, 6), (0.3, False, 0), (0.0, True, 3), (-0.2, False, 10)])
def test_inlet_contour_equals_the_numpy_arithmetic(flux, with_panel_flux, refinement):
    rng = np.random.default_rng(11)
    X = pancake_wall(6)
    X[1:-1] += 1e-3 * rng.normal(size=(len(X) - 2, 2))
    U = 0.05 * rng.normal(size=X.shape)
    U[[0, -1]] = 0.0
    panel_flux = 0.01 * rng.normal(size=len(X) - 1) if with_panel_flux else None
    fractions = inlet_fractions(12, refinement)
    panels, V, bubble, diagnostics = inlet_contour(X, U, flux, fractions, panel_flux)
    P, V_ref, bubble_ref, expected = _reference(X, U, flux, fractions, panel_flux)
    np.testing.assert_array_equal(panels.nodes, P)
    checked = Panels.from_polygon(P)  # the panels of the one call are those of the polygon
    for name in ("lengths", "tangents", "normals", "node_weights", "normal_weights",
                 "node_tangents", "node_normals"):
        np.testing.assert_array_equal(getattr(panels, name), getattr(checked, name), name)
    assert not panels.node_normals.flags.writeable
    speed = np.abs(V_ref).max()
    assert np.abs(V - V_ref).max() <= 1e-14 * speed
    assert np.abs(bubble - bubble_ref).max() <= 1e-14 * max(np.abs(bubble_ref).max(), speed)
    assert diagnostics.keys() == expected.keys()
    scales = {"flux_mismatch": 1.0, "wall_flux": panels.absolute_normal_flux(V_ref),
              "inflow": 1.0, "inlet_amplitude": speed, "wall_correction": speed,
              "inlet_panels": 1.0}
    for key, value in expected.items():
        assert abs(diagnostics[key] - value) <= 1e-13 * scales[key], key


def test_inlet_contour_errors_are_kept():
    X = pancake_wall(4)
    U = np.zeros_like(X)
    fractions = inlet_fractions(12, 6)
    closed = X.copy()
    closed[-1] = closed[0]
    with pytest.raises(StepRejected, match="the hinges X\\[0\\] and X\\[-1\\] coincide"):
        inlet_contour(closed, U, 0.1, fractions)
    with pytest.raises(ValueError, match="panel_flux must have one value per wall panel"):
        inlet_contour(X, U, 0.1, fractions, np.zeros(len(X)))
    bad = np.zeros(len(X) - 1)
    bad[3] = np.nan
    with pytest.raises(StepRejected, match="panel_flux must be finite"):
        inlet_contour(X, U, 0.1, fractions, bad)


def test_inlet_contour_rejects_an_invalid_closed_polygon_with_its_message():
    """The closed polygon's checks run inside the one compiled call and keep the messages
    of Panels.from_polygon, as a StepRejected naming the closed wall."""
    X = pancake_wall(4)
    U = np.zeros_like(X)
    fractions = inlet_fractions(12, 6)
    crossing = X.copy()
    crossing[len(X) // 2, 0] = -1.0  # a wall node pulled through the inlet
    with pytest.raises(ValueError) as expected:
        Panels.from_polygon(np.concatenate((crossing, inlet_contour(X, U, 0.1, fractions)[0]
                                            .nodes[len(X):])), "X (wall closed by the inlet)")
    with pytest.raises(StepRejected) as got:
        inlet_contour(crossing, U, 0.1, fractions)
    assert "self-intersecting" in str(got.value) and str(got.value) == str(expected.value)
    repeated = X.copy()
    repeated[2] = repeated[1]
    with pytest.raises(StepRejected, match=r"X \(wall closed by the inlet\) has repeated points "
                                           r"\(nodes 1 and 2 coincide\)"):
        inlet_contour(repeated, U, 0.1, fractions)
    with pytest.raises(StepRejected, match=r"must be counter-clockwise"):
        inlet_contour(X[::-1].copy(), U, 0.1, fractions)
