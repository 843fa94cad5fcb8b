"""Compiled geometry of a closed polygon and of the wall closed by the inlet
(:mod:`fluid_node.panels`, :func:`fluid_node.models.inlet_contour`).

Numba functions (``cache=True``, no fastmath). :func:`panel_frame` computes, in one
pass over the nodes, every per-node array of :class:`fluid_node.panels.Panels` and the
scalars its validation tests, with the arithmetic of the numpy formulas of that class
(element by element, in the same order: the same bits). :func:`first_defect` finds the
first defect of a polygon: a node
where the contour doubles back, or a pair of non-adjacent panels that cross or touch.
The tests are those the numpy check applied to all panel pairs whose bounding boxes
overlap (tests/unit/fluid/test_polygon_check.py keeps it as the reference), in the same
arithmetic and the same order, so that the first defect found, and hence the message,
is the same. :func:`checked_frame` is the two with the other tests of a valid polygon,
returning the first failed test as a code (:data:`TOO_FEW` ...) whose message
:mod:`fluid_node.panels` writes.

:func:`inlet_nodes` and :func:`inlet_velocity` are the arithmetic of
:func:`fluid_node.models.inlet.inlet_contour` (the formulas of that module's docstring,
element by element in the order of the numpy expressions they replace,
tests/unit/fluid/test_inlet_kernel.py keeps those as the reference; the sums over nodes
and panels run in node order, so that they equal numpy's pairwise and vectorised sums
to round-off): the inlet nodes on the chord, and the velocities on the validated panels.
:func:`closed_wall` is the whole closing in one call, as a run makes it (one call
instead of four, with the arrays boxed once: 15 against 50 us at the 70 panels of a
coarse pancake). The functions live in one module because numba's cache notices a
change of the calling function's own file only, not of the files of the functions it
calls. The checks that raise stay with the callers. :mod:`fluid_node.panels` and
:mod:`fluid_node.models.inlet` import this module (and numba) on the first call.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["checked_frame", "closed_wall", "first_defect", "inlet_nodes", "inlet_velocity",
           "panel_frame"]

TOO_FEW, NOT_FINITE, REPEATED, DOUBLES_BACK, PANELS_MEET, CLOCKWISE = range(1, 7)
"""The defect codes of :func:`checked_frame`, in the order of its tests (0: a valid
polygon)."""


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


@numba.njit(cache=True, error_model="numpy")
def checked_frame(nodes, repeated, collinear):
    """:func:`panel_frame` of ``nodes`` (n, 2) and the tests of a simple closed
    counter-clockwise polygon, in this order (the codes :data:`TOO_FEW` ...
    :data:`CLOCKWISE`): at least 3 nodes, finite
    coordinates, no panel shorter than ``repeated`` times the diameter (nor a diameter of
    zero), no node where the contour doubles back and no two panels that meet
    (:func:`first_defect` with tolerance ``collinear`` diameter^2), a positive area.

    Returns
    -------
    (defect, first, second, area, edges, lengths, tangents, normals, node_weights,
    normal_weights, node_tangents, node_normals): defect the code of the first failed
    test (0: none), first and second its nodes or panels (the non-finite node, the
    shortest panel, the node that doubles back, the two panels that meet; -1 where
    there is none), area the signed area. The arrays are set when the coordinates are
    finite and there are at least 3 nodes.
    """
    n = nodes.shape[0]
    if n < 3:
        empty, pairs = np.empty(0), np.empty((0, 2))
        return (TOO_FEW, -1, -1, 0.0, pairs, empty, pairs, pairs, empty, pairs, pairs,
                pairs)
    (bad, diameter, shortest, area, edges, lengths, tangents, normals, node_weights,
     normal_weights, node_tangents, node_normals) = panel_frame(nodes)
    if bad >= 0:
        defect, first, second = NOT_FINITE, bad, -1
    elif diameter == 0.0 or lengths[shortest] <= repeated * diameter:
        defect, first, second = REPEATED, shortest, -1
    else:
        kind, first, second = first_defect(nodes, edges, tangents, collinear * diameter**2)
        if kind == 1:
            defect = DOUBLES_BACK
        elif kind == 2:
            defect = PANELS_MEET
        else:
            defect = CLOCKWISE if area <= 0.0 else 0
    return (defect, first, second, area, edges, lengths, tangents, normals, node_weights,
            normal_weights, node_tangents, node_normals)


@numba.njit(cache=True, error_model="numpy")
def inlet_nodes(X, fractions):
    """The nodes of the closed polygon and the inlet's parabola at its nodes.

    Parameters
    ----------
    X : (n, 2) wall nodes, lower hinge X[0] to upper hinge X[n - 1].
    fractions : (m + 1,) inlet node positions along the chord from X[n - 1] to X[0],
        0 and 1 at the ends.

    Returns
    -------
    r : |X[0] - X[n - 1]|, the chord length (the rest is not finite when r = 0).
    t_x, t_y : the chord's direction t = (X[0] - X[n - 1]) / r.
    P : (n + m - 1, 2) the wall nodes followed by X[n - 1] + s_k t, s_k = r f_k,
        t = (X[0] - X[n - 1]) / r, k = 1 .. m - 1.
    profile : (m - 1,) sigma(s_k) = 4 s_k (r - s_k) / r^2.
    """
    n = X.shape[0]
    m = fractions.shape[0] - 1
    chord_x, chord_y = X[0, 0] - X[n - 1, 0], X[0, 1] - X[n - 1, 1]
    r = np.hypot(chord_x, chord_y)
    t_x, t_y = chord_x / r, chord_y / r
    P = np.empty((n + m - 1, 2))
    P[:n] = X
    profile = np.empty(m - 1)
    for k in range(m - 1):
        s = r * fractions[k + 1]
        P[n + k, 0] = X[n - 1, 0] + s * t_x
        P[n + k, 1] = X[n - 1, 1] + s * t_y
        profile[k] = 4.0 * s * (r - s) / r**2
    return r, t_x, t_y, P, profile


@numba.njit(cache=True, error_model="numpy")
def inlet_velocity(U, lengths, normals, node_normals, normal_weights, panel_flux, fractions,
                   r, t_x, t_y, profile, flux):
    """The nodal velocities and bubbles of the closed polygon and the sums of the flux
    balance (:mod:`fluid_node.models.inlet`).

    Parameters
    ----------
    U : (n, 2) wall velocities.
    lengths, normals, node_normals, normal_weights : of the closed polygon's N = n + m - 1
        panels (:class:`fluid_node.panels.Panels`).
    panel_flux : (n - 1,) F_j, or (0,) for none (then beta = 0).
    fractions, r, t_x, t_y, profile : of :func:`inlet_nodes`.
    flux : Q.

    Returns
    -------
    V : (N, 2) U at the wall nodes plus u_c n_i at the interior ones, -alpha sigma_k n_in
        at the inlet nodes (n_in = (t_y, -t_x)).
    bubble : (N,) beta_j = (F_j - Phi_j) / h_j on the wall panels, Phi_j =
        h_j n_j . (U_j + U_{j+1}) / 2; 0 on the inlet.
    finite : whether every F_j is finite.
    wall_flux : F_wall = sum_i m_i . V_i + sum_j h_j beta_j with the wall velocities
        before the correction (the inlet nodes at rest).
    size : int |V . n| ds of those velocities, the wall's gross motion (a scale of the
        mismatch that stays meaningful when Q passes through 0).
    amplitude : alpha = Q / sum_k sigma_k (w_k), w_k = (h_{k-1} + h_k) / 2 of the inlet
        panels, h = r diff(fractions).
    unit_flux : sum_i m_i . n_i over the interior wall nodes 1 .. n - 2.
    correction : u_c = (Q - F_wall) / unit_flux (not finite when unit_flux = 0).
    """
    n = U.shape[0]
    count = lengths.shape[0]
    V = np.zeros((count, 2))
    V[:n] = U
    bubble = np.zeros(count)
    finite = True
    if panel_flux.shape[0] > 0:
        for j in range(n - 1):
            finite = finite and np.isfinite(panel_flux[j])
            nodal = lengths[j] * (normals[j, 0] * (0.5 * (U[j, 0] + U[j + 1, 0]))
                                  + normals[j, 1] * (0.5 * (U[j, 1] + U[j + 1, 1])))
            bubble[j] = (panel_flux[j] - nodal) / lengths[j]
    wall_flux = 0.0
    for i in range(n):
        wall_flux += normal_weights[i, 0] * V[i, 0] + normal_weights[i, 1] * V[i, 1]
    bubble_flux = 0.0
    for j in range(count):
        bubble_flux += lengths[j] * bubble[j]
    wall_flux += bubble_flux
    size = 0.0
    for j in range(count):  # panels.absolute_normal_flux(V)
        following = j + 1 if j + 1 < count else 0
        start = V[j, 0] * normals[j, 0] + V[j, 1] * normals[j, 1]
        end = V[following, 0] * normals[j, 0] + V[following, 1] * normals[j, 1]
        size += lengths[j] * (abs(start) + abs(end))
    size *= 0.5
    weighted = 0.0
    for k in range(profile.shape[0]):
        before = 0.5 * r * (fractions[k + 1] - fractions[k])
        after = 0.5 * r * (fractions[k + 2] - fractions[k + 1])
        weighted += profile[k] * (before + after)
    amplitude = flux / weighted
    for k in range(profile.shape[0]):
        V[n + k, 0] = -amplitude * profile[k] * t_y
        V[n + k, 1] = -amplitude * profile[k] * -t_x
    unit_flux = 0.0
    for i in range(1, n - 1):
        unit_flux += (normal_weights[i, 0] * node_normals[i, 0]
                      + normal_weights[i, 1] * node_normals[i, 1])
    correction = (flux - wall_flux) / unit_flux
    for i in range(1, n - 1):
        V[i, 0] += correction * node_normals[i, 0]
        V[i, 1] += correction * node_normals[i, 1]
    return V, bubble, finite, wall_flux, size, amplitude, unit_flux, correction


@numba.njit(cache=True, error_model="numpy")
def closed_wall(X, U, fractions, panel_flux, flux, repeated, collinear):
    """The wall closed by the inlet in one call: the finiteness of X and U,
    :func:`inlet_nodes`, the closed polygon's :func:`checked_frame` and, on finite data
    and a valid polygon, :func:`inlet_velocity`.

    Returns
    -------
    (not_finite, r, defect, first, second, area, P, lengths, tangents, normals,
    node_weights, normal_weights, node_tangents, node_normals, V, bubble, finite,
    wall_flux, size, amplitude, unit_flux, correction): not_finite is 1 when X has a
    NaN or inf, 2 when U has one, else 0 (nothing after it is then meaningful); the rest
    are those of the three functions: nothing past r is meaningful when r = 0, and V and
    bubble are empty unless not_finite, r = 0 and defect all say the data are good.
    """
    not_finite = 0
    for i in range(X.shape[0]):
        if not (math.isfinite(X[i, 0]) and math.isfinite(X[i, 1])):
            not_finite = 1
            break
    for i in range(U.shape[0] if not_finite == 0 else 0):
        if not (math.isfinite(U[i, 0]) and math.isfinite(U[i, 1])):
            not_finite = 2
            break
    r, t_x, t_y, P, profile = inlet_nodes(X, fractions)
    (defect, first, second, area, _, lengths, tangents, normals, node_weights,
     normal_weights, node_tangents, node_normals) = checked_frame(P, repeated, collinear)
    if not_finite or r == 0.0 or defect:
        return (not_finite, r, defect, first, second, area, P, lengths, tangents, normals,
                node_weights, normal_weights, node_tangents, node_normals, np.empty((0, 2)),
                np.empty(0), True, 0.0, 0.0, 0.0, 0.0, 0.0)
    V, bubble, finite, wall_flux, size, amplitude, unit_flux, correction = inlet_velocity(
        U, lengths, normals, node_normals, normal_weights, panel_flux, fractions, r, t_x,
        t_y, profile, flux)
    return (0, r, defect, first, second, area, P, lengths, tangents, normals, node_weights,
            normal_weights, node_tangents, node_normals, V, bubble, finite, wall_flux, size,
            amplitude, unit_flux, correction)
