"""Panel geometry of closed counter-clockwise polygons."""

from __future__ import annotations

import numpy as np
import pytest
from fluid_shapes import ellipse

from fluid_node.operators import laplace_operators, stokes_operators
from fluid_node.panels import Panels

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


def test_square_geometry():
    panels = Panels.from_polygon(SQUARE)
    assert np.all(panels.lengths == 2.0)
    assert panels.tangents == pytest.approx(np.array([[1, 0], [0, 1], [-1, 0], [0, -1]]))
    assert panels.normals == pytest.approx(np.array([[0, -1], [1, 0], [0, 1], [-1, 0]]))
    assert panels.corner_angles == pytest.approx(np.full(4, np.pi / 2))
    assert panels.perimeter == 8.0
    assert panels.node_weights == pytest.approx(np.full(4, 2.0))
    # The closed integral of n vanishes, and the P1 flux of x is the area (divergence 1).
    assert np.abs(panels.normal_weights.sum(axis=0)).max() < 1e-15
    assert panels.normal_flux(np.column_stack((SQUARE[:, 0], 0 * SQUARE[:, 0]))) == 4.0


def test_reflex_corner_and_regular_polygon_angles():
    angles = Panels.from_polygon(L_SHAPE).corner_angles
    assert angles == pytest.approx(np.pi / 2 * np.array([1, 1, 1, 3, 1, 1]))
    n = 12
    assert Panels.from_polygon(ellipse(n, 1.0, 1.0)).corner_angles == pytest.approx(
        np.full(n, np.pi - 2 * np.pi / n)
    )


def test_node_normals_are_second_order_on_smooth_contours():
    errors = []
    for n in (32, 64, 128):
        s = 2 * np.pi * np.arange(n) / n
        t = s + 0.3 * np.sin(s)  # smoothly graded nodes
        polygon = np.column_stack((np.cos(t), 0.5 * np.sin(t)))
        exact = np.column_stack((polygon[:, 0], 4 * polygon[:, 1]))
        exact /= np.linalg.norm(exact, axis=1)[:, None]
        errors.append(np.abs(Panels.from_polygon(polygon).node_normals - exact).max())
    assert np.all(np.log2(np.array(errors[:-1]) / errors[1:]) > 1.9)


@pytest.mark.parametrize("polygon", [SQUARE, L_SHAPE, ellipse(40, 1.0, 0.3)])
def test_rigid_mode_free_terms_match_the_corner_angles(polygon):
    """Laplace: c_i = interior angle / (2 pi); Stokes: the trace of the 2x2 block c_i is
    2 alpha / (2 pi) as well (its deviatoric part depends on the corner's orientation)."""
    panels = Panels.from_polygon(polygon)
    _, _, double, _ = laplace_operators(panels)
    alpha = panels.corner_angles
    assert np.diag(double) == pytest.approx(alpha / (2 * np.pi), abs=1e-13)
    _, stokes = stokes_operators(panels, 1.0)
    n = panels.n
    blocks = stokes.reshape(2, n, 2, n)[:, np.arange(n), :, np.arange(n)]
    assert np.trace(blocks, axis1=1, axis2=2) == pytest.approx(alpha / np.pi, abs=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_compiled_frame_equals_the_numpy_formulas(seed):
    """Panels.from_polygon takes every array from the compiled pass
    (fluid_node.kernels.polygon.panel_frame): bit for bit the numpy formulas, which a Panels
    built from its four arrays uses, on graded polygons with tiny panels."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 200))
    angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
    polygon = np.column_stack((3.0 * np.cos(angle), 0.2 * np.sin(angle))) + rng.normal(size=2)
    panels = Panels.from_polygon(polygon)
    edges = np.roll(polygon, -1, axis=0) - polygon
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    tangents = edges / lengths[:, None]
    assert np.array_equal(panels.lengths, lengths) and np.array_equal(panels.tangents, tangents)
    assert np.array_equal(panels.normals, np.column_stack((tangents[:, 1], -tangents[:, 0])))
    plain = Panels(panels.nodes, panels.lengths, panels.tangents, panels.normals)
    for name in ("node_weights", "normal_weights", "node_tangents", "node_normals"):
        compiled, formula = getattr(panels, name), getattr(plain, name)
        assert np.array_equal(compiled, formula), name
        assert not compiled.flags.writeable


def test_polygon_messages():
    """The checks of the compiled pass keep their messages."""
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match=r"wall must be finite \(NaN or inf at node 2\)"):
        Panels.from_polygon(np.where(np.arange(4)[:, None] == 2, np.inf, square), "wall")
    with pytest.raises(ValueError, match=r"wall has repeated points \(nodes 4 and 0 coincide\)"):
        Panels.from_polygon(np.concatenate((square, square[:1])), "wall")
    with pytest.raises(ValueError, match=r"wall must be counter-clockwise \(signed area > 0\), "
                                         r"got area -1\.000e\+00"):
        Panels.from_polygon(square[::-1], "wall")
    with pytest.raises(ValueError, match=r"wall has repeated points"):
        Panels.from_polygon(np.zeros((3, 2)), "wall")
