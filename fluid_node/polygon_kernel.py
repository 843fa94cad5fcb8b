"""Compiled simplicity check of a closed polygon (:func:`fluid_node.panels.validate_polygon`).

One numba function (``cache=True``) that finds the first defect of a polygon: a node
where the contour doubles back, or a pair of non-adjacent panels that cross or touch.
The tests are those the numpy check applied to all panel pairs whose bounding boxes
overlap (tests/unit/fluid/test_polygon_check.py keeps it as the reference), in the same
arithmetic and the same order, so that the first defect found, and hence the message,
is the same. :mod:`fluid_node.panels` imports this module (and numba) on the first check.
"""

from __future__ import annotations

import math

import numba

__all__ = ["first_defect"]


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
