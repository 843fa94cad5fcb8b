"""Compiled Laplace collocation rows: the double layer formed, the single layer applied.

The numerical work of :func:`fluid_node.operators.laplace_collocation_system` as a numba
kernel (``cache=True``, no fastmath) over the (node, panel) pairs, on one thread
(:func:`laplace_rows`) or with the rows shared among numba's threads
(:func:`laplace_rows_threaded`, the same result bit for bit). The formulas are those of
:mod:`fluid_node.panel_integrals` (its module docstring: the local coordinates a, b, u0, u1,
theta, log r^2 and the moments), in the same order of operations:
:func:`~fluid_node.panel_integrals.laplace_integrals` for the single layer of the P1 flux and the
double layer of the P1 potential, :func:`~fluid_node.panel_integrals.laplace_bubble_single` for
the single layer of the panels' normal bubbles. The collocation points are the polygon's
nodes; a node's own two panels get exact local coordinates (a = 0 or h, b = 0, theta =
0), as ``panel_moments(..., target_index=...)`` gives them.

Per target node i the kernel sets

- row i of c + K, the double layer against the nodal potential (panel j's start value to
  column j, its end value to column j + 1), with the free term c = -sum_j K_ij on the
  diagonal;
- entry i of V (dphi/dn): the single layer against the flux's start and end values of
  every panel, plus the bubbles' single layer against their amplitudes,

so that the (n, n) single-layer matrices are never formed. The numpy assembly built from
the panel integrals (:func:`fluid_node.operators.laplace_operators`, which the tests keep) gives
the same to round-off.

Importing this module imports numba; the kernels are compiled on their first call, or
loaded from numba's cache (the per-user cache directory: :mod:`fluid_node.kernels`).
"""

from __future__ import annotations

import math

import numba

__all__ = ["laplace_rows", "laplace_rows_threaded"]

_SCALE = -1.0 / (2.0 * math.pi)
"""G = -log r / (2 pi) and dG/dn_y = b / (2 pi r^2): the factor of the integrals."""


@numba.njit(cache=True, error_model="numpy")
def _rows(first_row, last_row, nodes, tangents, normals, lengths, q_start, q_end, bubble,
          double, applied):
    """Rows first_row .. last_row - 1 of :func:`laplace_rows`."""
    n = lengths.shape[0]
    with_bubble = bubble.shape[0] > 0
    for i in range(first_row, last_row):
        x, y = nodes[i, 0], nodes[i, 1]
        own_end = i - 1 if i > 0 else n - 1
        row = double[i]
        for j in range(n):
            row[j] = 0.0
        total = 0.0
        for j in range(n):
            h = lengths[j]
            if j == i:
                a, b = 0.0, 0.0
            elif j == own_end:
                a, b = h, 0.0
            else:
                dx = x - nodes[j, 0]
                dy = y - nodes[j, 1]
                a = dx * tangents[j, 0] + dy * tangents[j, 1]
                b = dx * normals[j, 0] + dy * normals[j, 1]
            u0 = -a
            u1 = h - a
            b_sq = b * b
            r0_sq = u0 * u0 + b_sq
            r1_sq = u1 * u1 + b_sq
            log0 = 0.0 if r0_sq == 0.0 else math.log(r0_sq)
            log1 = 0.0 if r1_sq == 0.0 else math.log(r1_sq)
            theta = 0.0 if b == 0.0 else math.atan2(b * h, b_sq + u0 * u1)
            # the log moments against {1, u} and their shape-function integrals
            zeroth = 0.5 * (u1 * log1 - u0 * log0) - h + b * theta
            first = 0.25 * (r1_sq * log1 - r0_sq * log0 - (u1 * u1 - u0 * u0))
            single1 = (first + a * zeroth) / h
            single0 = zeroth - single1
            # the double layer: moments theta and b (L1 - L0) / 2
            d_first = 0.5 * b * (log1 - log0)
            double1 = (d_first + a * theta) / h
            double0 = theta - double1
            row[j] += -_SCALE * double0
            following = j + 1 if j + 1 < n else 0
            row[following] += -_SCALE * double1
            total += _SCALE * single0 * q_start[j] + _SCALE * single1 * q_end[j]
            if with_bubble:
                cube0, cube1 = u0 * u0 * u0, u1 * u1 * u1
                second = ((cube1 * log1 - cube0 * log0) / 6.0 - (cube1 - cube0) / 9.0
                          + b * b * (h - b * theta) / 3.0)
                combined = 6.0 * (-second + (h - 2.0 * a) * first
                                  + a * (h - a) * zeroth) / (h * h)
                total += -combined / (2.0 * math.pi) * bubble[j]
        row_sum = 0.0
        for j in range(n):
            row_sum += row[j]
        row[i] -= row_sum
        applied[i] = total


@numba.njit(cache=True, error_model="numpy")
def laplace_rows(nodes, tangents, normals, lengths, q_start, q_end, bubble, double,
                 applied):
    """Set c + K and V (dphi/dn) at the n nodes (module docstring).

    Parameters
    ----------
    nodes, tangents, normals : (n, 2) the panels' start nodes (the collocation points),
        unit tangents and outward normals; lengths : (n,).
    q_start, q_end : (n,) dphi/dn at the start and the end of every panel.
    bubble : (n,) the panels' normal-bubble amplitudes, or (0,) for none.
    double : (n, n), set to c + K acting on the nodal potential.
    applied : (n,), set to V (dphi/dn).
    """
    _rows(0, lengths.shape[0], nodes, tangents, normals, lengths, q_start, q_end, bubble,
          double, applied)


@numba.njit(cache=True, error_model="numpy", parallel=True)
def laplace_rows_threaded(nodes, tangents, normals, lengths, q_start, q_end, bubble, double,
                          applied, blocks):
    """:func:`laplace_rows` with its rows in ``blocks`` contiguous blocks shared among
    numba's threads (every row computed by the same operations)."""
    n = lengths.shape[0]
    for block in numba.prange(blocks):
        _rows(block * n // blocks, (block + 1) * n // blocks, nodes, tangents, normals,
              lengths, q_start, q_end, bubble, double, applied)
