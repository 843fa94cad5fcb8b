"""Reference curves and Hermite basis: exact lengths, areas, hinges and interpolation."""

import numpy as np
import pytest

from structure_node.forms import area
from structure_node.geometry import arc_curve, pancake_curve
from structure_node.hermite import HermiteMesh


def _discrete_area(curve, quadrature_points=6):
    mesh = HermiteMesh(curve.node_parameters, quadrature_points)
    x, Dx, _ = mesh.interpolate(curve.initial_dofs().ravel())
    return area(mesh, x, Dx, curve.hinges)


def test_pancake_closed_forms():
    r, w = 1.0 / 3.0, 9.0
    curve = pancake_curve(r, w, 64)
    assert curve.length == pytest.approx(2 * w + 5 / 3 * np.pi * r, rel=1e-15)
    np.testing.assert_allclose(curve.hinges, [[-r * np.sqrt(3) / 2, -r / 2],
                                              [-r * np.sqrt(3) / 2, r / 2]])
    # exact curve ends at the hinges and is parametrised by arc length
    np.testing.assert_allclose(curve.positions(np.array([0.0, curve.length])), curve.hinges,
                               atol=1e-15)
    s = np.linspace(0, curve.length, 20001)
    p = curve.positions(s)
    assert np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) == pytest.approx(
        curve.length, rel=1e-7)
    np.testing.assert_allclose(np.linalg.norm(curve.tangents(s), axis=1), 1.0, rtol=1e-15)
    # polygon (shoelace) area of a fine sampling, closed by the chord
    shoelace = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - p[:, 1] * np.roll(p[:, 0], -1))
    assert shoelace == pytest.approx(curve.exact_area, rel=1e-7)


def test_tangents_are_arc_length_derivatives():
    curve = pancake_curve(0.3, 2.0, 8)
    s = np.linspace(0.01, curve.length - 0.01, 500)
    step = 1e-6
    fd = (curve.positions(s + step) - curve.positions(s - step)) / (2 * step)
    np.testing.assert_allclose(fd, curve.tangents(s), atol=1e-8)


def test_arc_closed_forms():
    curve = arc_curve(2.0, 1.5, 16)
    alpha = np.arcsin(1.5 / 4.0)
    assert curve.length == pytest.approx(2.0 * (2 * np.pi - 2 * alpha))
    np.testing.assert_allclose(np.linalg.norm(curve.hinges, axis=1), 2.0)
    assert curve.hinges[1, 1] - curve.hinges[0, 1] == pytest.approx(1.5)
    np.testing.assert_allclose(curve.positions(np.array([0.0, curve.length])), curve.hinges,
                               atol=1e-14)


def test_arc_discrete_area_converges_at_fourth_order():
    """Hermite interpolation of a smooth curve (positions and tangents): area error O(h^4)."""
    errors = [abs(_discrete_area(arc_curve(1.0, 1.0, n)) - arc_curve(1.0, 1.0, n).exact_area)
              for n in (16, 32, 64)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 3.8), rates


def _initial_strain(curve, quadrature_points=6):
    mesh = HermiteMesh(curve.node_parameters, quadrature_points)
    _, Dx, _ = mesh.interpolate(curve.initial_dofs().ravel())
    return np.abs(np.linalg.norm(Dx, axis=-1) - 1).max()


def test_pancake_nodes_on_the_joins_make_the_initial_curve_fourth_order():
    """With nodes on the four joins of arcs and edges every element interpolates a smooth
    piece, so the initial strain and area error fall as h^4; with uniform nodes straddling
    the curvature jumps the strain there is O(1) in the element and falls irregularly."""
    sizes = (64, 128, 256)
    curves = [pancake_curve(1 / 3, 9.0, n) for n in sizes]
    joins = np.pi / 9 + np.array([0.0, 9.0, 9.0 + np.pi / 3, 18.0 + np.pi / 3])
    for curve in curves:
        assert np.min(np.abs(curve.node_parameters[:, None] - joins), axis=0).max() < 1e-12
    strains = np.array([_initial_strain(c) for c in curves])
    areas = np.array([abs(_discrete_area(c) - c.exact_area) for c in curves])
    assert np.all(np.log2(strains[:-1] / strains[1:]) > 3.8), strains
    assert np.all(np.log2(areas[:-1] / areas[1:]) > 3.5), areas
    straddling = _initial_strain(pancake_curve(1 / 3, 9.0, 64, nodes_at_joins=False))
    assert straddling > 5 * strains[0]


@pytest.mark.parametrize("elements", [5, 16, 24, 32, 153])
def test_coarse_meshes_keep_the_joins_and_the_symmetry(elements):
    curve = pancake_curve(1 / 3, 9.0, elements)
    joins = np.pi / 9 + np.array([0.0, 9.0, 9.0 + np.pi / 3, 18.0 + np.pi / 3])
    assert np.min(np.abs(curve.node_parameters[:, None] - joins), axis=0).max() < 1e-12
    h = np.diff(curve.node_parameters)
    assert len(h) == elements and np.all(h > 0)
    np.testing.assert_allclose(h, h[::-1], rtol=1e-12)


def test_grading_refines_curved_ends():
    curve = pancake_curve(1 / 3, 9.0, 153, grading=4.0)
    h = np.diff(curve.node_parameters)
    assert np.all(h > 0)
    assert curve.node_parameters[0] == 0.0 and curve.node_parameters[-1] == curve.length
    centre = len(h) // 2
    straight = h[len(h) // 4]
    assert h[0] < straight / 3 and h[-1] < straight / 3 and h[centre] < straight / 3
    # symmetric about the middle of the curve, smooth (neighbour ratio close to 1)
    np.testing.assert_allclose(h, h[::-1], rtol=1e-9)
    assert np.max(h[1:] / h[:-1]) < 1.3


def test_hermite_reproduces_cubics():
    s = np.array([0.0, 0.3, 1.1, 1.5])
    mesh = HermiteMesh(s, 4)
    poly = np.array([0.2, -1.0, 0.5, 0.7])        # x(s) = sum poly[j] s^j, y = 2 x
    value = np.polynomial.polynomial.polyval(s, poly)
    slope = np.polynomial.polynomial.polyval(s, np.polynomial.polynomial.polyder(poly))
    dofs = np.stack([value, 2 * value, slope, 2 * slope], axis=1).ravel()
    x, Dx, D2x = mesh.interpolate(dofs)
    sq = s[None, :-1] + mesh.xi[:, None] * np.diff(s)[None, :]          # (Q, E)
    np.testing.assert_allclose(x[..., 0], np.polynomial.polynomial.polyval(sq, poly))
    d2 = np.polynomial.polynomial.polyder(poly, 2)
    np.testing.assert_allclose(D2x[..., 1], 2 * np.polynomial.polynomial.polyval(sq, d2))
    np.testing.assert_allclose(mesh.weights.sum(), 1.5)


def test_reference_curve_from_a_scene_section():
    from structure_node.geometry import reference_curve

    curve = reference_curve({"kind": "arc", "radius": 2.0, "chord": 1.0, "elements": 10})
    # the default hinge refinement (8) splits the two hinge elements: 10 + 2 * 8
    assert curve.kind == "arc" and curve.elements == 26
    assert reference_curve().length == pytest.approx(18 + 5 / 9 * np.pi)
    with pytest.raises(ValueError, match="geometry.chord"):
        reference_curve({"kind": "arc", "radius": 1.0, "chord": 2.0})
