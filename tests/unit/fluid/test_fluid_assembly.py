"""The fused Stokes assembly (node rows and panel-point rows in one pass, the double
layer applied to the velocity without forming it) against the separate operators."""

import numpy as np
import pytest

from fluid_node.operators import stokes_collocation_system, stokes_operators
from fluid_node.panel_integrals import panel_moments
from fluid_node.panels import Panels


def _contour():
    """A half ellipse (16 panels, hinges at nodes 0 and 16) closed by a 4-panel inlet."""
    angle = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 17)
    wall = np.column_stack((0.6 * np.cos(angle), np.sin(angle)))
    inlet = np.column_stack((np.zeros(3), [0.5, 0.0, -0.5]))
    return Panels.from_polygon(np.concatenate((wall, inlet)))


def test_mixed_rows_of_panel_moments_match_separate_calls():
    panels = _contour()
    n = panels.n
    nodes = np.array([1, 5, n - 1])
    panel, fraction = np.array([0, n - 1, 7]), np.array([0.5, 0.5, 0.3])
    points = (
        panels.nodes[panel] + (fraction * panels.lengths[panel])[:, None] * panels.tangents[panel]
    )
    geometry = (panels.nodes, panels.tangents, panels.normals, panels.lengths)
    mixed = panel_moments(
        np.concatenate((panels.nodes[nodes], points)),
        *geometry,
        target_index=np.concatenate((nodes, [-1, -1, -1])),
        target_panel=np.concatenate(([-1, -1, -1], panel)),
    )
    at_nodes = panel_moments(panels.nodes[nodes], *geometry, target_index=nodes)
    at_points = panel_moments(points, *geometry, target_panel=panel)
    for field in vars(mixed):
        both = np.concatenate((getattr(at_nodes, field), getattr(at_points, field)))
        assert np.array_equal(getattr(mixed, field), both), field


def test_fused_rows_match_the_node_and_point_operators():
    panels = _contour()
    n = panels.n
    split = ((0, n - 1), (16, 16))
    kept = np.setdiff1d(np.arange(n), [0, 16])
    panel, fraction = np.array([0, 15, n - 1, 16]), np.array([0.5, 0.5, 0.5, 0.5])
    single, double = stokes_operators(panels, 0.3, kept, panel, fraction, split)
    node_single, node_double = stokes_operators(panels, 0.3, split=split)
    point_single, point_double = stokes_operators(panels, 0.3, (), panel, fraction, split)
    p = len(panel)
    for fused, nodal, point in (
        (single, node_single, point_single),
        (double, node_double, point_double),
    ):
        expected = np.concatenate((nodal[kept], point[:p], nodal[n + kept], point[p:]))
        assert np.array_equal(fused, expected)
    rng = np.random.default_rng(3)
    velocity = rng.normal(size=(n, 2))
    system_single, applied = stokes_collocation_system(
        panels, 0.3, velocity, kept, panel, fraction, split
    )
    assert np.array_equal(system_single, single)
    exact = double @ velocity.T.reshape(-1)
    assert np.abs(applied - exact).max() <= 1e-13 * np.abs(exact).max()
    # a uniform translation is reproduced exactly by construction of the free term
    _, moved = stokes_collocation_system(
        panels, 0.3, np.tile([0.7, -1.3], (n, 1)), kept, panel, fraction, split
    )
    assert np.abs(moved).max() < 1e-13


def _bubble_double_layer_by_quadrature(panels, bubble, target):
    """(1/pi) int r (r r . n) / r^4 . beta_j n_j 6 xi (1 - xi) ds over every panel j,
    r = target - y, by adaptive quadrature (the target is off the panels' interiors or on
    a panel line, where the stresslet of a normal density vanishes)."""
    from scipy.integrate import quad

    total = np.zeros(2)
    for j in range(panels.n):
        start, t, n, h = panels.nodes[j], panels.tangents[j], panels.normals[j], panels.lengths[j]

        def integrand(s, component, start=start, t=t, n=n, h=h):
            r = target - (start + s * t)
            r2 = r @ r
            if r2 == 0.0:
                return 0.0
            return (r[component] * (r @ n) ** 2 / r2**2 / np.pi
                    * 6 * (s / h) * (1 - s / h))

        for component in (0, 1):
            total[component] += bubble[j] * quad(integrand, 0.0, h, args=(component,),
                                                 limit=200, epsabs=1e-13)[0]
    return total


def test_bubble_double_layer_matches_quadrature():
    """The normal bubbles' stresslet in the fused assembly (node rows and panel-point rows,
    the free term including the bubble's value at the point) against quadrature: the
    rows are (c + K) applied to P1 + bubble velocity, so with zero nodal velocity they are
    K(bubble) + c b(x), with b(x) the bubble at the collocation point (zero at the nodes)
    and c = I / 2 inside a straight panel."""
    panels = _contour()
    n = panels.n
    split = ((0, n - 1), (16, 16))
    kept = np.array([1, 5, 9, n - 2])
    panel, fraction = np.array([0, n - 1, 7]), np.array([0.5, 0.5, 0.3])
    rng = np.random.default_rng(4)
    bubble = rng.normal(size=n)
    zero = np.zeros((n, 2))
    _, applied = stokes_collocation_system(panels, 0.3, zero, kept, panel, fraction, split,
                                           bubble)
    along = (fraction * panels.lengths[panel])[:, None] * panels.tangents[panel]
    points = panels.nodes[panel] + along
    targets = np.concatenate((panels.nodes[kept], points))
    at_point = np.zeros((len(targets), 2))
    at_point[len(kept):] = ((6 * fraction * (1 - fraction) * bubble[panel])[:, None]
                            * panels.normals[panel])
    for row, target in enumerate(targets):
        expected = _bubble_double_layer_by_quadrature(panels, bubble, target) + 0.5 * at_point[row]
        got = applied.reshape(2, -1)[:, row]
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10)


def test_laplace_bubble_single_layer_matches_quadrature():
    """int G 6 xi (1 - xi) ds, G = -log r / (2 pi), at every node for every panel: on the
    node's own panels (log singular at the end point), the neighbours and far panels."""
    from scipy.integrate import quad

    from fluid_node.operators import laplace_operators

    panels = _contour()
    bubble = laplace_operators(panels)[3]
    for i, j in ((3, 3), (3, 2), (3, 4), (3, 9), (0, panels.n - 1), (10, 1)):
        start, t, h = panels.nodes[j], panels.tangents[j], panels.lengths[j]

        def integrand(s, start=start, t=t, h=h, target=panels.nodes[i]):
            r = max(np.hypot(*(target - start - s * t)), 1e-300)
            return -np.log(r) / (2 * np.pi) * 6 * (s / h) * (1 - s / h)

        assert bubble[i, j] == pytest.approx(quad(integrand, 0.0, h, limit=200)[0],
                                             rel=1e-10, abs=1e-14)
