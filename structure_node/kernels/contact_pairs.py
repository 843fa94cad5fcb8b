"""The contact's compiled loops (``structure_node.contact``): the sample points of the
Hermite curve, and the candidate pairs of the membrane filtered in one pass.

``sample_points``: p_i = sum_a N_a(xi_i) scale_a u_a over the four shape functions of the
sample's element (the product B x of the sampling matrix, without scipy's per-call cost,
which was most of the contact's cost per Newton iteration when no pair is near).

``cKDTree.query_pairs`` gives the pairs of samples (i, k), i < k, closer than the search
radius; every such pair stands for the four (point, segment) pairs (i, k - 1), (i, k),
(k, i - 1), (k, i), segment j running from sample j to j + 1. Those off the polyline and
those of neighbours along the membrane (the same or adjacent elements, or a reference arc
gap below ``reach``) are dropped here, without the four temporary arrays per pair a numpy
version needs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from structure_node.kernels import JIT

__all__ = ["membrane_pairs", "sample_points"]


@njit(**JIT)
def membrane_pairs(close, arc, element, reach):
    """(point, segment) of the sample pairs ``close`` (m, 2), neighbours dropped.

    Parameters
    ----------
    close : int64 (m, 2), the pairs of samples within the search radius.
    arc : (n,) reference arc length of every sample.
    element : int64 (n,) the element of every sample.
    reach : float, the arc gap below which a point and a segment are neighbours.

    Returns
    -------
    point, segment : int64 arrays of the kept pairs (a pair may appear twice).
    """
    n = arc.shape[0]
    m = close.shape[0]
    point = np.empty(4 * m, dtype=np.int64)
    segment = np.empty(4 * m, dtype=np.int64)
    count = 0
    for row in range(m):
        for side in range(2):
            p = close[row, side]
            other = close[row, 1 - side]
            for s in (other - 1, other):
                if s < 0 or s >= n - 1:
                    continue
                if abs(element[p] - element[s]) <= 1:
                    continue
                gap = max(arc[s] - arc[p], arc[p] - arc[s + 1], 0.0)
                if gap < reach:
                    continue
                point[count] = p
                segment[count] = s
                count += 1
    return point[:count], segment[:count]


@njit(**JIT)
def sample_points(coefficients, first_dof, dofs):
    """The samples (n, 2): p_i,k = sum_a coefficients[i, a] dofs[first_dof[i] + 2 a + k]
    (``coefficients`` (n, 4) the shape functions times their scale, ``first_dof`` (n,) the
    first global dof 4 e of each sample's element)."""
    n = coefficients.shape[0]
    out = np.zeros((n, 2))
    for i in range(n):
        base = first_dof[i]
        for a in range(4):
            c = coefficients[i, a]
            out[i, 0] += c * dofs[base + 2 * a]
            out[i, 1] += c * dofs[base + 2 * a + 1]
    return out
