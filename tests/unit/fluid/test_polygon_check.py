"""The compiled polygon check (fluid_node.kernels.polygon) against the numpy check it
replaced, kept here as the reference: the same first defect on random valid,
self-intersecting, touching and folded polygons."""

import numpy as np
import pytest

from fluid_node.kernels.polygon import first_defect
from fluid_node.panels import COLLINEAR_TOLERANCE, _validated, previous, validate_polygon


def _reference_defect(nodes, edges, tangents, diameter):
    """The numpy check of fluid_node.panels._check_simple before it was compiled, returning
    (kind, i, j) as first_defect does instead of raising."""
    t_in = previous(tangents)
    cross = t_in[:, 0] * tangents[:, 1] - t_in[:, 1] * tangents[:, 0]
    dot = np.einsum("ij,ij->i", t_in, tangents)
    folded = (np.abs(cross) < 1e-12) & (dot < 0.0)
    if np.any(folded):
        return 1, int(np.argmax(folded)), -1
    tol = COLLINEAR_TOLERANCE * diameter**2
    n = len(nodes)
    slack = np.sqrt(tol)
    lo = np.minimum(nodes, nodes + edges) - slack
    hi = np.maximum(nodes, nodes + edges) + slack
    overlap = (lo[:, None, 0] <= hi[None, :, 0]) & (lo[None, :, 0] <= hi[:, None, 0])
    overlap &= (lo[:, None, 1] <= hi[None, :, 1]) & (lo[None, :, 1] <= hi[:, None, 1])
    first, second = np.nonzero(np.triu(overlap, 2))
    keep = ~((first == 0) & (second == n - 1))
    first, second = first[keep], second[keep]

    def orientation(p, q, r):
        c = (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0])
        return np.where(np.abs(c) <= tol, 0, np.sign(c))

    def within(r, p, q):
        return np.all((r >= np.minimum(p, q) - slack) & (r <= np.maximum(p, q) + slack),
                      axis=-1)

    p1, p2 = nodes[first], nodes[first] + edges[first]
    p3, p4 = nodes[second], nodes[second] + edges[second]
    d1, d2 = orientation(p3, p4, p1), orientation(p3, p4, p2)
    d3, d4 = orientation(p1, p2, p3), orientation(p1, p2, p4)
    hit = ((d1 * d2) < 0) & ((d3 * d4) < 0)
    hit |= (d1 == 0) & within(p1, p3, p4)
    hit |= (d2 == 0) & within(p2, p3, p4)
    hit |= (d3 == 0) & within(p3, p1, p2)
    hit |= (d4 == 0) & within(p4, p1, p2)
    if np.any(hit):
        k = int(np.argmax(hit))
        return 2, int(first[k]), int(second[k])
    return 0, -1, -1


def _polygons():
    rng = np.random.default_rng(7)
    for n in (3, 4, 7, 20, 61):
        angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
        radius = rng.uniform(0.3, 1.0, n)
        yield np.column_stack((radius * np.cos(angle), radius * np.sin(angle)))  # simple
        yield rng.uniform(-1.0, 1.0, (n, 2))  # mostly self-intersecting
    grid = rng.integers(0, 4, (200, 12, 2)).astype(float)  # collinear and touching cases
    yield from grid
    yield np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 0.0], [0.0, 1.0]])  # touching
    yield np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [1.0, 1.0]])  # doubles back
    yield np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 0.5 + 1e-16], [0.0, 1.0]])


def test_the_compiled_check_finds_the_defect_the_numpy_check_found():
    found = set()
    for polygon in _polygons():
        edges = np.concatenate((polygon[1:], polygon[:1])) - polygon
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        if np.min(lengths) == 0.0:
            continue  # repeated points: rejected before the check
        tangents = edges / lengths[:, None]
        diameter = float(np.max(np.ptp(polygon, axis=0)))
        expected = _reference_defect(polygon, edges, tangents, diameter)
        got = first_defect(polygon, edges, tangents, COLLINEAR_TOLERANCE * diameter**2)
        assert tuple(got) == expected, polygon
        found.add(expected[0])
    assert found == {0, 1, 2}


def test_messages_name_the_defect():
    with pytest.raises(ValueError, match=r"panels 0 and 2 meet"):
        validate_polygon(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match=r"doubles back at node 1"):
        validate_polygon(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    nodes, _, lengths, _ = _validated(square, "square")
    assert np.array_equal(nodes, square) and np.allclose(lengths, 1.0)
