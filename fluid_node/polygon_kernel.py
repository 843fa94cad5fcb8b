"""Compiled geometry and simplicity check of a closed polygon (:mod:`fluid_node.panels`).

Two numba functions (``cache=True``, no fastmath). :func:`panel_frame` computes, in one
pass over the nodes, every per-node array of :class:`fluid_node.panels.Panels` and the
scalars its validation tests, with the arithmetic of the numpy formulas of that class
(element by element, in the same order: the same bits). :func:`first_defect` finds the
first defect of a polygon: a node
where the contour doubles back, or a pair of non-adjacent panels that cross or touch.
The tests are those the numpy check applied to all panel pairs whose bounding boxes
overlap (tests/unit/fluid/test_polygon_check.py keeps it as the reference), in the same
arithmetic and the same order, so that the first defect found, and hence the message,
is the same. :mod:`fluid_node.panels` imports this module (and numba) on the first check.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["first_defect", "panel_frame"]


@numba.njit(cache=True)
def _orientation(p_x, p_y, q_x, q_y, r_x, r_y, tol):
    """Sign (-1, 0, 1) of cross(q - p, r - p), zero within ``tol``."""
    cross = (q_x - p_x) * (r_y - p_y) - (q_y - p_y) * (r_x - p_x)
    if abs(cross) <= tol:
        return 0.0
    return 1.0 if cross > 0.0 else -1.0


@numba.njit(cache=True)
def _within(r_x, r_y, p_x, p_y, q_x, q_y, slack):
    """Whether r (known collinear with p, q) lies in the segment's bounding box."""
    return (min(p_x, q_x) - slack <= r_x <= max(p_x, q_x) + slack
            and min(p_y, q_y) - slack <= r_y <= max(p_y, q_y) + slack)


@numba.njit(cache=True)
def first_defect(nodes, edges, tangents, tol):
    """The first defect of the closed polygon ``nodes`` (n, 2) with panel ``edges`` and
    unit ``tangents`` (n, 2), orientation tests zero within ``tol``.

    Returns
    -------
    (kind, i, j) : (0, -1, -1) for a simple polygon; (1, i, -1) if the contour doubles
    back at node i (the first such node); (2, i, j) if panels i < j, not adjacent, cross
    or touch (the first such pair in the order of i, then j, among the pairs whose
    bounding boxes, widened by sqrt(tol), overlap).
    """
    n = nodes.shape[0]
    for i in range(n):
        previous = i - 1 if i > 0 else n - 1
        cross = tangents[previous, 0] * tangents[i, 1] - tangents[previous, 1] * tangents[i, 0]
        dot = tangents[previous, 0] * tangents[i, 0] + tangents[previous, 1] * tangents[i, 1]
        if abs(cross) < 1e-12 and dot < 0.0:
            return 1, i, -1
    slack = math.sqrt(tol)
    for i in range(n):
        a_x, a_y = nodes[i, 0], nodes[i, 1]
        b_x, b_y = a_x + edges[i, 0], a_y + edges[i, 1]
        lo_x, hi_x = min(a_x, b_x) - slack, max(a_x, b_x) + slack
        lo_y, hi_y = min(a_y, b_y) - slack, max(a_y, b_y) + slack
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through the closing panel
            c_x, c_y = nodes[j, 0], nodes[j, 1]
            d_x, d_y = c_x + edges[j, 0], c_y + edges[j, 1]
            if not (lo_x <= max(c_x, d_x) + slack and min(c_x, d_x) - slack <= hi_x
                    and lo_y <= max(c_y, d_y) + slack and min(c_y, d_y) - slack <= hi_y):
                continue
            d1 = _orientation(c_x, c_y, d_x, d_y, a_x, a_y, tol)
            d2 = _orientation(c_x, c_y, d_x, d_y, b_x, b_y, tol)
            d3 = _orientation(a_x, a_y, b_x, b_y, c_x, c_y, tol)
            d4 = _orientation(a_x, a_y, b_x, b_y, d_x, d_y, tol)
            if ((d1 * d2 < 0.0 and d3 * d4 < 0.0)
                    or (d1 == 0.0 and _within(a_x, a_y, c_x, c_y, d_x, d_y, slack))
                    or (d2 == 0.0 and _within(b_x, b_y, c_x, c_y, d_x, d_y, slack))
                    or (d3 == 0.0 and _within(c_x, c_y, a_x, a_y, b_x, b_y, slack))
                    or (d4 == 0.0 and _within(d_x, d_y, a_x, a_y, b_x, b_y, slack))):
                return 2, i, j
    return 0, -1, -1


@numba.njit(cache=True, error_model="numpy")
def panel_frame(nodes):
    """The panels of the closed polygon ``nodes`` (n, 2) and the scalars of its validation.

    With panel j from node j to node j + 1 (cyclic): edges e_j, lengths h_j = hypot(e_j),
    unit tangents t_j = e_j / h_j, outward normals (t_y, -t_x), nodal weights
    w_i = (h_i + h_{i-1}) / 2, normal weights m_i = (h_i n_i + h_{i-1} n_{i-1}) / 2 and nodal
    tangents (h_{i-1} t_i + h_i t_{i-1}) / hypot(...) with their normals, turned as the
    panels' (:class:`fluid_node.panels.Panels`).

    Returns
    -------
    (bad, diameter, shortest, area, edges, lengths, tangents, normals, node_weights,
    normal_weights, node_tangents, node_normals): bad is the first node with a non-finite coordinate
    (-1: none; the arrays are then not set), diameter the larger side of the bounding box,
    shortest the first panel of the smallest length, area the shoelace signed area
    (positive counter-clockwise, summed in node order). A panel of zero length gives
    non-finite tangents (the caller rejects the polygon first).
    """
    n = nodes.shape[0]
    edges = np.empty((n, 2))
    lengths = np.empty(n)
    tangents = np.empty((n, 2))
    normals = np.empty((n, 2))
    node_weights = np.empty(n)
    normal_weights = np.empty((n, 2))
    node_tangents = np.empty((n, 2))
    node_normals = np.empty((n, 2))
    for i in range(n):
        if not (math.isfinite(nodes[i, 0]) and math.isfinite(nodes[i, 1])):
            return (i, 0.0, 0, 0.0, edges, lengths, tangents, normals, node_weights,
                    normal_weights, node_tangents, node_normals)
    low_x, high_x = nodes[0, 0], nodes[0, 0]
    low_y, high_y = nodes[0, 1], nodes[0, 1]
    shortest = 0
    cross_sum, cross_back = 0.0, 0.0
    for j in range(n):
        following = j + 1 if j + 1 < n else 0
        x, y = nodes[j, 0], nodes[j, 1]
        low_x, high_x = min(low_x, x), max(high_x, x)
        low_y, high_y = min(low_y, y), max(high_y, y)
        e_x, e_y = nodes[following, 0] - x, nodes[following, 1] - y
        h = math.hypot(e_x, e_y)
        edges[j, 0], edges[j, 1] = e_x, e_y
        lengths[j] = h
        if h < lengths[shortest]:
            shortest = j
        t_x, t_y = e_x / h, e_y / h
        tangents[j, 0], tangents[j, 1] = t_x, t_y
        normals[j, 0], normals[j, 1] = t_y, -t_x
        cross_sum += x * nodes[following, 1]
        cross_back += nodes[following, 0] * y
    for i in range(n):
        previous = i - 1 if i > 0 else n - 1
        h_prev, h_next = lengths[previous], lengths[i]
        node_weights[i] = 0.5 * (h_next + h_prev)
        normal_weights[i, 0] = 0.5 * (h_next * normals[i, 0] + h_prev * normals[previous, 0])
        normal_weights[i, 1] = 0.5 * (h_next * normals[i, 1] + h_prev * normals[previous, 1])
        t_x = h_prev * tangents[i, 0] + h_next * tangents[previous, 0]
        t_y = h_prev * tangents[i, 1] + h_next * tangents[previous, 1]
        size = math.hypot(t_x, t_y)
        node_tangents[i, 0], node_tangents[i, 1] = t_x / size, t_y / size
        node_normals[i, 0], node_normals[i, 1] = t_y / size, -(t_x / size)
    diameter = max(high_x - low_x, high_y - low_y)
    return (-1, diameter, shortest, 0.5 * (cross_sum - cross_back), edges, lengths, tangents,
            normals, node_weights, normal_weights, node_tangents, node_normals)
