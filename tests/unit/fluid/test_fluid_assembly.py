"""The fused Stokes assembly (node rows and panel-point rows in one pass, the double
layer applied to the velocity without forming it) against the separate operators."""

import numpy as np

from fluid_node.kernels import panel_moments
from fluid_node.operators import (
    stokes_collocation_operators,
    stokes_collocation_system,
    stokes_operators,
    stokes_panel_point_operators,
)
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
    single, double = stokes_collocation_operators(panels, 0.3, kept, panel, fraction, split)
    node_single, node_double = stokes_operators(panels, 0.3, split)
    point_single, point_double = stokes_panel_point_operators(panels, 0.3, panel, fraction, split)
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
