"""The contact's candidate pairs of the membrane, filtered in one compiled pass
(``structure_node.contact``).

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

__all__ = ["membrane_pairs"]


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
