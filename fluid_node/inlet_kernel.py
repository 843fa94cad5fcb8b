"""Compiled arithmetic of :func:`fluid_node.models.inlet_contour` (the wall closed by the
inlet, the compatible boundary velocities).

Two numba functions (``cache=True``, no fastmath) with the formulas of the models' module
docstring, element by element in the order of the numpy expressions they replace
(tests/unit/fluid/test_inlet_kernel.py keeps those as the reference); the sums over
nodes and panels run in node order, so that they equal numpy's (pairwise and vectorised
summation) to round-off. :func:`inlet_nodes` places the inlet nodes on the chord,
:func:`inlet_velocity` builds the velocities on the validated panels. The checks that
raise stay with the caller. :mod:`fluid_node.models` imports this module (and numba) on
the first call.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["inlet_nodes", "inlet_velocity"]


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
    balance (models' module docstring).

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
    size : int |V . n| ds of those velocities when Q = 0 (the mismatch's scale), else 0.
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
    if flux == 0.0:  # panels.absolute_normal_flux(V)
        for j in range(count):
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
