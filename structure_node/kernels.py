"""Compiled (numba) element loops of the membrane: fields, forms, traction load, assembly.

Why: on the paper's meshes (80 elements, 6 Gauss points) every array of a Newton iteration
has a few hundred entries, so the time went into the Python and numpy call overhead of
dozens of small array operations per residual and tangent, not into arithmetic. These
kernels do each job in one loop over the elements, with no temporaries per element.

Conventions (as :mod:`structure_node.hermite`): the local dof (a, k) of element e is the
global dof 4 e + 2 a + k, so the 8 local dofs of element e are ``dofs[4 e : 4 e + 8]`` and
a local vector or matrix is indexed by i = 2 a + k. D^j N_a(s) = hat_j[q, a] scale_j[a]
with, on an element of length h,

    scale_0 = (1, h, 1, h),   scale_1 = (1/h, 1, 1/h, 1),   scale_2 = (1/h^2, 1/h, 1/h^2, 1/h),

and the fields at the points of a table are D^j x(q) = sum_a hat_j[q, a] (scale_j[a] u_a).
``tables`` stacks hat_0, hat_1, hat_2, shape (3, Q, 4). The band storage is LAPACK's
``gbsv`` layout of BAND_ROWS = 3 BANDWIDTH + 1 rows: A[i, j] in row 2 BANDWIDTH + i - j,
column j, over the free dofs (``free_index`` maps a global dof to its free index, -1 for the
hinge positions), in column-major (Fortran) order as LAPACK's, so that a column of the band
is contiguous in memory (the LU and the assembly run down columns). The formulas of the
forms and of the traction load are derived in :mod:`structure_node.forms` and
:mod:`structure_node.transfer`; J a = (a_y, -a_x).

All kernels are compiled with ``cache=True`` (the first call of a kernel compiles it and writes
the cache beside this file, about 13 s for all of them; later processes load it, about 0.3 s)
and numpy's error model: a division by zero gives inf or nan, as in numpy, and the solver's
finiteness checks see it. No fastmath: the operations are those written, in that order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "BANDWIDTH",
    "BAND_ROWS",
    "banded_solve",
    "bordered_direction",
    "element_products",
    "fields",
    "load_matrices",
    "load_vectors",
    "max_strain",
    "membrane_matrices",
    "membrane_vectors",
    "panel_fluxes",
    "roundoff_floor",
    "step_residual",
    "step_tangent",
    "tension",
]

_JIT = {"cache": True, "error_model": "numpy"}

ROUNDOFF_FACTOR = 4.0
"""Safety factor of :func:`roundoff_floor` over the residual's response to x rounded
(measured at converged steps of the paper's inflation, 64 to 2048 elements: the residual
of x moved by one ulp per entry at random is 0.4-0.9 of eps | |K| |x| |_2; the evaluation's
own rounding adds to it). The estimate before, eps |K|_1 max|x| sqrt(n), was 400 to 2700
times that response (docs/design.md#structure)."""

BANDWIDTH = 7
"""Half bandwidth of the free-dof matrices (8 dofs per element, `hermite.HermiteMesh`); a
compile-time constant of the kernels, so that the LU's inner loops have fixed lengths."""

BAND_ROWS = 3 * BANDWIDTH + 1
"""Rows of LAPACK ``gbsv`` band storage: BANDWIDTH workspace rows for the pivoting fill-in,
then the 2 BANDWIDTH + 1 diagonals; A[i, j] sits in row 2 BANDWIDTH + i - j."""


# -- building blocks ---------------------------------------------------------------------

@njit(**_JIT)
def _scale(order, h):
    """scale_order of an element of length h (module docstring), a 4-tuple."""
    if order == 0:
        return 1.0, h, 1.0, h
    inverse = 1.0 / h
    if order == 1:
        return inverse, 1.0, inverse, 1.0
    inverse_squared = 1.0 / (h * h)
    return inverse_squared, inverse, inverse_squared, inverse


@njit(**_JIT)
def _scaled(scale, vector, base):
    """The 8 scaled local dofs scale[a] vector[base + 2 a + k], i = 2 a + k, a tuple (the
    factors of `_point` that do not depend on the point, formed once per element)."""
    return (scale[0] * vector[base], scale[0] * vector[base + 1],
            scale[1] * vector[base + 2], scale[1] * vector[base + 3],
            scale[2] * vector[base + 4], scale[2] * vector[base + 5],
            scale[3] * vector[base + 6], scale[3] * vector[base + 7])


@njit(**_JIT)
def _point(table, q, scaled, k):
    """sum_a table[q, a] scaled[2 a + k]: component k at point q of the field whose
    `_scaled` local dofs are ``scaled``."""
    return (table[q, 0] * scaled[k] + table[q, 1] * scaled[2 + k]
            + table[q, 2] * scaled[4 + k] + table[q, 3] * scaled[6 + k])


@njit(**_JIT)
def _combined(first, second, sign, base):
    """The 8 local dofs of first + sign * second from global dof ``base`` on, a tuple."""
    return (first[base] + sign * second[base], first[base + 1] + sign * second[base + 1],
            first[base + 2] + sign * second[base + 2], first[base + 3] + sign * second[base + 3],
            first[base + 4] + sign * second[base + 4], first[base + 5] + sign * second[base + 5],
            first[base + 6] + sign * second[base + 6], first[base + 7] + sign * second[base + 7])


@njit(**_JIT)
def tension(stretch, stiffness, kirchhoff):
    """Tension law f(nu) and g(nu) = f'(nu) / nu at stretches nu (scalars or arrays).

    String: f = c (1 - 1/nu), g = c / nu^3; Kirchhoff-Love (c_k = c / 2):
    f = c_k (nu^2 - 1), g = 2 c_k.

    Parameters
    ----------
    stretch : float or ndarray
        nu = |Dx|.
    stiffness : float
        c.
    kirchhoff : bool
        The Kirchhoff-Love law, else the string's.
    """
    if kirchhoff:
        ck = 0.5 * stiffness
        return ck * (stretch * stretch - 1.0), 2.0 * ck + 0.0 * stretch  # g shaped as nu
    inverse = 1.0 / stretch
    return stiffness * (1.0 - inverse), stiffness * inverse * inverse * inverse


@njit(**_JIT)
def _scatter_band(matrix, base, free_index, band):
    """band += the local 8 x 8 ``matrix`` of the element whose first dof is ``base``
    (hinge rows and columns dropped; column by column, down the band's memory order).
    An element without hinge dofs has the consecutive free dofs first..first + 7: its
    entries are added without the index look-ups."""
    first = free_index[base]
    if first >= 0 and free_index[base + 7] == first + 7:
        for j in range(8):
            for i in range(8):
                band[2 * BANDWIDTH + i - j, first + j] += matrix[i, j]
        return
    for j in range(8):
        column = free_index[base + j]
        if column < 0:
            continue
        for i in range(8):
            row = free_index[base + i]
            if row >= 0:
                band[2 * BANDWIDTH + row - column, column] += matrix[i, j]


@njit(**_JIT)
def _element_product(stacked, e, dofs, relative, out):
    """out = K_e u_e, the 8 x 8 element matrix ``stacked[e]`` times the local dofs u_e;
    ``relative``: positions relative to the element's first node (u_0 := 0,
    u_2 := x_{e+1} - x_e, exact for a matrix that annihilates translations)."""
    base = 4 * e
    if relative:
        local = (0.0, 0.0, dofs[base + 2], dofs[base + 3], dofs[base + 4] - dofs[base],
                 dofs[base + 5] - dofs[base + 1], dofs[base + 6], dofs[base + 7])
    else:
        local = (dofs[base], dofs[base + 1], dofs[base + 2], dofs[base + 3], dofs[base + 4],
                 dofs[base + 5], dofs[base + 6], dofs[base + 7])
    out[:] = 0.0
    for j in range(8):                        # the 8 sums side by side, each in j order
        for i in range(8):
            out[i] += stacked[e, i, j] * local[j]


@njit(**_JIT)
def _products(first, second):
    """products[q, a, b] = first[q, a] second[q, b] of two tables (P, 4): the element
    matrices' integrands that only depend on the rule, formed once per kernel call."""
    products = np.empty((first.shape[0], 4, 4))
    for q in range(first.shape[0]):
        for a in range(4):
            for b in range(4):
                products[q, a, b] = first[q, a] * second[q, b]
    return products


@njit(**_JIT)
def _membrane_vector(slopes, e, weights, table, h, stiffness, kirchhoff, out):
    """out (8,) = element vector of (f(|Dx|) Dx, Dw) on element e:
    sum_q hat_1[q, a] w_q f(nu_q) Dx_k(q), times scale_1[a]."""
    scale = _scale(1, h)
    out[:] = 0.0
    for q in range(table.shape[0]):
        dx, dy = slopes[q, e, 0], slopes[q, e, 1]
        f, _ = tension(math.sqrt(dx * dx + dy * dy), stiffness, kirchhoff)
        wf = weights[q, e] * f
        density_x, density_y = wf * dx, wf * dy
        for a in range(4):
            out[2 * a] += table[q, a] * density_x
            out[2 * a + 1] += table[q, a] * density_y
    for a in range(4):
        out[2 * a] *= scale[a]
        out[2 * a + 1] *= scale[a]


@njit(**_JIT)
def _membrane_matrix(slopes, e, weights, pairs, h, stiffness, kirchhoff, density, out):
    """out (8, 8) = element matrix of (C Du, Dw), C = f I + g Dx Dx^T:
    sum_q hat_1[q, a] hat_1[q, b] w_q C_km(q), times scale_1[a] scale_1[b] (symmetric);
    ``pairs`` = `_products` (hat_1, hat_1), ``density`` (Q, 3) is workspace for w C_xx,
    w C_xy, w C_yy."""
    scale = _scale(1, h)
    points = pairs.shape[0]
    for q in range(points):
        dx, dy = slopes[q, e, 0], slopes[q, e, 1]
        f, g = tension(math.sqrt(dx * dx + dy * dy), stiffness, kirchhoff)
        wf, wg = weights[q, e] * f, weights[q, e] * g
        density[q, 0] = wg * dx * dx + wf
        density[q, 1] = wg * dx * dy
        density[q, 2] = wg * dy * dy + wf
    for a in range(4):
        for b in range(a, 4):
            xx = xy = yy = 0.0
            for q in range(points):
                pair = pairs[q, a, b]
                xx += pair * density[q, 0]
                xy += pair * density[q, 1]
                yy += pair * density[q, 2]
            pair = scale[a] * scale[b]
            xx, xy, yy = xx * pair, xy * pair, yy * pair
            out[2 * a, 2 * b], out[2 * a, 2 * b + 1] = xx, xy
            out[2 * a + 1, 2 * b], out[2 * a + 1, 2 * b + 1] = xy, yy
            out[2 * b, 2 * a], out[2 * b + 1, 2 * a] = xx, xy
            out[2 * b, 2 * a + 1], out[2 * b + 1, 2 * a + 1] = xy, yy


# -- traction load (structure_node.transfer) ----------------------------------------------

@njit(**_JIT)
def _panel_terms(dofs, previous, traction, e, h, corners, tables, segment, panels, normal):
    """Panel geometry and traction of element e, and J D xbar at its load points.

    With k = len(corners) - 1 panels per element, panel l runs from X_l to X_{l+1}
    (X_l = x at xi = l / k, ``corners`` = hat_0 there), e_l = X_{l+1} - X_l, h_l = |e_l|,
    nu_l = J e_l and tau_l = (T_j + T_{j+1}) / 2 . nu_l / h_l with j = k e + l. Fills
    ``panels[l] = (e_x, e_y, h_l, tau_l)`` and ``normal[q] = J D xbar(q)``,
    D xbar = D (x + x_n) / 2, at the load points (``tables``: the load rule's).
    """
    k = corners.shape[0] - 1
    base = 4 * e
    position = _scaled(_scale(0, h), dofs, base)
    start_x = _point(corners, 0, position, 0)
    start_y = _point(corners, 0, position, 1)
    for panel in range(k):
        end_x = _point(corners, panel + 1, position, 0)
        end_y = _point(corners, panel + 1, position, 1)
        ex, ey = end_x - start_x, end_y - start_y
        length = math.hypot(ex, ey)
        j = k * e + panel
        mean_x = 0.5 * (traction[j, 0] + traction[j + 1, 0])
        mean_y = 0.5 * (traction[j, 1] + traction[j + 1, 1])
        panels[panel, 0], panels[panel, 1], panels[panel, 2] = ex, ey, length
        panels[panel, 3] = (mean_x * ey + mean_y * -ex) / length
        start_x, start_y = end_x, end_y
    mean = _scaled(_scale(1, h), _combined(dofs, previous, 1.0, base), 0)
    for q in range(segment.shape[0]):
        normal[q, 0] = 0.5 * _point(tables[1], q, mean, 1)
        normal[q, 1] = -(0.5 * _point(tables[1], q, mean, 0))


@njit(**_JIT)
def _load_vector(traction, e, h, corners, tables, weights, segment, panels, normal, bubble,
                 out):
    """out (8,) = element vector of the load f on element e (after `_panel_terms`):

        f = sum_l [N(s_l) c0_l + N(s_{l+1}) c1_l] + sum_l tau_l int_l N J D xbar ds,
        c0_l = h_l (2 T_j + T_{j+1}) / 6 - tau_l nu_l / 2,
        c1_l = h_l (T_j + 2 T_{j+1}) / 6 - tau_l nu_l / 2.
    """
    k = corners.shape[0] - 1
    scale = _scale(0, h)
    out[:] = 0.0
    bubble[:] = 0.0
    for panel in range(k):
        ex, ey, length, tau = panels[panel, 0], panels[panel, 1], panels[panel, 2], panels[panel, 3]
        half_x, half_y = 0.5 * tau * ey, 0.5 * tau * -ex
        j = k * e + panel
        c0_x = length * (2.0 * traction[j, 0] + traction[j + 1, 0]) / 6.0 - half_x
        c0_y = length * (2.0 * traction[j, 1] + traction[j + 1, 1]) / 6.0 - half_y
        c1_x = length * (traction[j, 0] + 2.0 * traction[j + 1, 0]) / 6.0 - half_x
        c1_y = length * (traction[j, 1] + 2.0 * traction[j + 1, 1]) / 6.0 - half_y
        for a in range(4):
            start, end = corners[panel, a] * scale[a], corners[panel + 1, a] * scale[a]
            out[2 * a] += start * c0_x + end * c1_x
            out[2 * a + 1] += start * c0_y + end * c1_y
    for q in range(segment.shape[0]):
        w = weights[q, e] * panels[segment[q], 3]
        density_x, density_y = w * normal[q, 0], w * normal[q, 1]
        for a in range(4):
            bubble[2 * a] += tables[0, q, a] * density_x
            bubble[2 * a + 1] += tables[0, q, a] * density_y
    for a in range(4):
        out[2 * a] += bubble[2 * a] * scale[a]
        out[2 * a + 1] += bubble[2 * a + 1] * scale[a]


@njit(**_JIT)
def _load_matrix(traction, e, h, corners, tables, pairs, weights, segment, panels, normal,
                 half, differences, out):
    """out (8, 8) = element matrix of df/dx on element e (traction fixed; after
    `_panel_terms`). With t_l = e_l / h_l and de_l/du_b = N_b(s_{l+1}) - N_b(s_l) =: d_lb,

        d tau / d e = (J^T Tbar - tau t) / h,    d (tau nu) / d e = nu (d tau/d e)^T + tau J,
        df_a/du_b = sum_l d_lb [N_a(s_l) D0_l + N_a(s_{l+1}) D1_l]           (end points)
                  + sum_q N_a D N_b w_q tau_l(q) J / 2                       (bubble, D xbar)
                  + sum_l M_la (d tau_l / d e)^T d_lb                        (bubble, tau)

    with D0 = (2 T_j + T_{j+1}) / 6 t^T - d(tau nu)/de / 2, D1 likewise with
    (T_j + 2 T_{j+1}) / 6, and M_la = int_l N_a J D xbar ds (the load points are ordered
    by sub-interval, Q of each). ``pairs`` = `_products` (hat_0, hat_1) of the load rule;
    ``half`` (k Q,) and ``differences`` (4,) are workspace for w_q tau_l(q) / 2 and d_lb.
    """
    k = corners.shape[0] - 1
    points = segment.shape[0]
    per_panel = points // k
    position, slope = _scale(0, h), _scale(1, h)
    for q in range(points):
        half[q] = 0.5 * (weights[q, e] * panels[segment[q], 3])
    for a in range(4):
        for b in range(4):
            total = 0.0
            for q in range(points):
                total += pairs[q, a, b] * half[q]
            bubble = total * (position[a] * slope[b])
            out[2 * a, 2 * b], out[2 * a, 2 * b + 1] = 0.0, bubble
            out[2 * a + 1, 2 * b], out[2 * a + 1, 2 * b + 1] = -bubble, 0.0
    for panel in range(k):
        ex, ey, length, tau = panels[panel, 0], panels[panel, 1], panels[panel, 2], panels[panel, 3]
        tx, ty = ex / length, ey / length
        j = k * e + panel
        mean_x = 0.5 * (traction[j, 0] + traction[j + 1, 0])
        mean_y = 0.5 * (traction[j, 1] + traction[j + 1, 1])
        dtau_x, dtau_y = (-mean_y - tau * tx) / length, (mean_x - tau * ty) / length
        nu_x, nu_y = ey, -ex
        # d (tau nu)/d e / 2, J = [[0, 1], [-1, 0]]
        half_xx, half_xy = 0.5 * (nu_x * dtau_x), 0.5 * (nu_x * dtau_y + tau)
        half_yx, half_yy = 0.5 * (nu_y * dtau_x - tau), 0.5 * (nu_y * dtau_y)
        w0_x = (2.0 * traction[j, 0] + traction[j + 1, 0]) / 6.0
        w0_y = (2.0 * traction[j, 1] + traction[j + 1, 1]) / 6.0
        w1_x = (traction[j, 0] + 2.0 * traction[j + 1, 0]) / 6.0
        w1_y = (traction[j, 1] + 2.0 * traction[j + 1, 1]) / 6.0
        d0 = (w0_x * tx - half_xx, w0_x * ty - half_xy, w0_y * tx - half_yx, w0_y * ty - half_yy)
        d1 = (w1_x * tx - half_xx, w1_x * ty - half_xy, w1_y * tx - half_yx, w1_y * ty - half_yy)
        for b in range(4):
            differences[b] = corners[panel + 1, b] * position[b] - corners[panel, b] * position[b]
        for a in range(4):
            moment_x = moment_y = 0.0
            for q in range(panel * per_panel, (panel + 1) * per_panel):
                weighted = weights[q, e] * tables[0, q, a] * position[a]
                moment_x += weighted * normal[q, 0]
                moment_y += weighted * normal[q, 1]
            start_a, end_a = corners[panel, a] * position[a], corners[panel + 1, a] * position[a]
            for b in range(4):
                difference = differences[b]
                start, end = start_a * difference, end_a * difference
                mx, my = moment_x * difference, moment_y * difference
                out[2 * a, 2 * b] += start * d0[0] + end * d1[0] + mx * dtau_x
                out[2 * a, 2 * b + 1] += start * d0[1] + end * d1[1] + mx * dtau_y
                out[2 * a + 1, 2 * b] += start * d0[2] + end * d1[2] + my * dtau_x
                out[2 * a + 1, 2 * b + 1] += start * d0[3] + end * d1[3] + my * dtau_y


# -- element arrays (the forms' and the transfer's public API) ----------------------------

@njit(**_JIT)
def fields(table, order, lengths, dofs):
    """D^order x at the points of ``table`` (P, 4) on every element, (P, E, 2).

    D^j x(q) = sum_a hat_j[q, a] scale_j[a] u_a (module docstring).
    """
    out = np.empty((table.shape[0], lengths.shape[0], 2))
    for e in range(lengths.shape[0]):
        scaled = _scaled(_scale(order, lengths[e]), dofs, 4 * e)
        for q in range(table.shape[0]):
            out[q, e, 0] = _point(table, q, scaled, 0)
            out[q, e, 1] = _point(table, q, scaled, 1)
    return out


@njit(**_JIT)
def membrane_vectors(slopes, weights, table, lengths, stiffness, kirchhoff):
    """Element vectors (4, E, 2) of the membrane form (f(|Dx|) Dx, Dw).

    Parameters
    ----------
    slopes : ndarray, shape (Q, E, 2)
        Dx at the quadrature points.
    weights : ndarray, shape (Q, E)
        Quadrature weights times h_e.
    table : ndarray, shape (Q, 4)
        hat_1.
    lengths : ndarray, shape (E,)
    stiffness, kirchhoff
        As `tension`.
    """
    out = np.empty((4, lengths.shape[0], 2))
    local = np.empty(8)
    for e in range(lengths.shape[0]):
        _membrane_vector(slopes, e, weights, table, lengths[e], stiffness, kirchhoff, local)
        for i in range(8):
            out[i // 2, e, i % 2] = local[i]
    return out


@njit(**_JIT)
def membrane_matrices(slopes, weights, table, lengths, stiffness, kirchhoff):
    """Element matrices (4, 4, E, 2, 2) of the membrane tangent (C Du, Dw),
    C = f I + g Dx Dx^T (arguments as `membrane_vectors`)."""
    out = np.empty((4, 4, lengths.shape[0], 2, 2))
    local, density = np.empty((8, 8)), np.empty((table.shape[0], 3))
    pairs = _products(table, table)
    for e in range(lengths.shape[0]):
        _membrane_matrix(slopes, e, weights, pairs, lengths[e], stiffness, kirchhoff, density,
                         local)
        for i in range(8):
            for j in range(8):
                out[i // 2, j // 2, e, i % 2, j % 2] = local[i, j]
    return out


@njit(**_JIT)
def element_products(stacked, dofs, relative):
    """Global vector sum_e K_e u_e of the element matrices ``stacked`` (E, 8, 8) (rows
    and columns i = 2 a + k); ``relative``: each element's positions relative to its first
    node (exact for matrices that annihilate translations, with the round-off of the
    relative positions)."""
    out = np.zeros(dofs.shape[0])
    local = np.empty(8)
    for e in range(stacked.shape[0]):
        _element_product(stacked, e, dofs, relative, local)
        for i in range(8):
            out[4 * e + i] += local[i]
    return out


@njit(**_JIT)
def load_vectors(dofs, previous, traction, lengths, corners, tables, weights, segment):
    """Element vectors (4, E, 2) of the traction load f = dP/dv.

    Parameters
    ----------
    dofs, previous : ndarray, shape (4 (E + 1),)
        x_{n+1} and x_n.
    traction : ndarray, shape (k E + 1, 2)
        At the interface points.
    lengths : ndarray, shape (E,)
    corners : ndarray, shape (k + 1, 4)
        hat_0 at xi = l / k, l = 0..k.
    tables : ndarray, shape (3, k Q, 4)
        The load rule's hat_j.
    weights : ndarray, shape (k Q, E)
        The load rule's weights times h_e.
    segment : ndarray of int, shape (k Q,)
        Sub-interval of each load point.
    """
    k = corners.shape[0] - 1
    out = np.empty((4, lengths.shape[0], 2))
    panels, normal = np.empty((k, 4)), np.empty((segment.shape[0], 2))
    local, bubble = np.empty(8), np.empty(8)
    for e in range(lengths.shape[0]):
        _panel_terms(dofs, previous, traction, e, lengths[e], corners, tables, segment, panels,
                     normal)
        _load_vector(traction, e, lengths[e], corners, tables, weights, segment, panels, normal,
                     bubble, local)
        for i in range(8):
            out[i // 2, e, i % 2] = local[i]
    return out


@njit(**_JIT)
def load_matrices(dofs, previous, traction, lengths, corners, tables, weights, segment):
    """Element matrices (4, 4, E, 2, 2) of the load tangent df/dx (traction fixed),
    arguments as `load_vectors`."""
    k = corners.shape[0] - 1
    out = np.empty((4, 4, lengths.shape[0], 2, 2))
    panels, normal = np.empty((k, 4)), np.empty((segment.shape[0], 2))
    half, local, differences = np.empty(segment.shape[0]), np.empty((8, 8)), np.empty(4)
    pairs = _products(tables[0], tables[1])
    for e in range(lengths.shape[0]):
        _panel_terms(dofs, previous, traction, e, lengths[e], corners, tables, segment, panels,
                     normal)
        _load_matrix(traction, e, lengths[e], corners, tables, pairs, weights, segment, panels,
                     normal, half, differences, local)
        for i in range(8):
            for j in range(8):
                out[i // 2, j // 2, e, i % 2, j % 2] = local[i, j]
    return out


@njit(**_JIT)
def panel_fluxes(dofs, previous, velocity, older, c2, lengths, tables, weights, segment,
                 panels):
    """Panel fluxes F_j = int_j v x D xbar ds, (k E,) in the order of s, plus with
    c2 != 0 (BDF2) c2 int_j (x_n - x_{n-1}) x D (x_{n+1} - x_{n-1}) / 2 ds
    (`InterfaceTransfer.panel_flux`); ``panels`` = k, the rest as `load_vectors`,
    ``velocity`` v and ``older`` x_{n-1}."""
    out = np.zeros(panels * lengths.shape[0])
    for e in range(lengths.shape[0]):
        base = 4 * e
        position, slope = _scale(0, lengths[e]), _scale(1, lengths[e])
        mean = moved = spread = _scaled(slope, _combined(dofs, previous, 1.0, base), 0)
        if c2 != 0.0:
            moved = _scaled(position, _combined(previous, older, -1.0, base), 0)
            spread = _scaled(slope, _combined(dofs, older, -1.0, base), 0)
        local_velocity = _scaled(position, velocity, base)
        for q in range(segment.shape[0]):
            vx = _point(tables[0], q, local_velocity, 0)
            vy = _point(tables[0], q, local_velocity, 1)
            mx = 0.5 * _point(tables[1], q, mean, 0)
            my = 0.5 * _point(tables[1], q, mean, 1)
            cross = vx * my - vy * mx
            if c2 != 0.0:
                moved_x = _point(tables[0], q, moved, 0)
                moved_y = _point(tables[0], q, moved, 1)
                spread_x = 0.5 * _point(tables[1], q, spread, 0)
                spread_y = 0.5 * _point(tables[1], q, spread, 1)
                cross = cross + c2 * (moved_x * spread_y - moved_y * spread_x)
            out[panels * e + segment[q]] += weights[q, e] * cross
    return out


# -- the solver's residual and tangent ---------------------------------------------------

@njit(**_JIT)
def step_residual(dofs, previous, traction, pressure, mass_weight, predictor, lengths,
                  weights, tables, load_weights, load_tables, segment, corners, free_index,
                  bending, hessian, mass, stiffness, kirchhoff, chord, residual, gradient,
                  slopes):
    """The step residual on the free dofs and what the solver's tests need, in one pass.

    Over all dofs (`StructureSolver._evaluate`)::

        internal = a(x) + B x                 (membrane form + bending, relative positions)
        gradient = A'' x = A'(x)              (the area gradient)
        inertia  = c0^2 M x - predictor       (if ``mass`` has elements)
        R = internal - lambda gradient + inertia - F(x)   (F: if ``traction`` has rows)

    Parameters
    ----------
    dofs, previous : ndarray, shape (4 (E + 1),)
        x and x_n.
    traction : ndarray, shape (k E + 1, 2) or (0, 2)
        None: no rows.
    pressure, mass_weight : float
        lambda and c0^2.
    predictor : ndarray, shape (4 (E + 1),) or (0,)
        The known part of the mass term, M (c0 (c1 x_n + c2 x_{n-1}) + c1 v_n + c2 v_{n-1}).
    lengths, weights, tables : mesh data
        Element lengths (E,), quadrature weights (Q, E), hat_j (3, Q, 4).
    load_weights, load_tables, segment, corners : load rule
        As `load_vectors`.
    free_index : ndarray of int, shape (4 (E + 1),)
    bending, hessian, mass : ndarray, shape (E, 8, 8)
        Element matrices of B, A'' and M (mass: shape (0, 8, 8) without inertia).
    stiffness, kirchhoff
        As `tension`.
    chord : float
        The inlet chord's part of twice the area (`forms.inlet_chord`).
    residual, gradient : ndarray, shape (n_free,)
        Output: R and A'(x) on the free dofs.
    slopes : ndarray, shape (Q, E, 2)
        Output: Dx at the quadrature points.

    Returns
    -------
    scale : float
        |internal| + |lambda| |gradient| + |inertia| + |F| (free dofs, 2-norms).
    volume : float
        A = (sum_q w_q (x Dy - y Dx) + chord) / 2, the enclosed area (`forms.area`).
    norm : float
        |R|.
    finite : bool
        R, the area and the scale are finite.
    """
    n = dofs.shape[0]
    elements = lengths.shape[0]
    loaded = traction.shape[0] > 0
    inertial = mass.shape[0] > 0
    membrane, bent = np.zeros(n), np.zeros(n)
    area, moving, load = np.zeros(n), np.zeros(n), np.zeros(n)
    local, bubble = np.empty(8), np.empty(8)
    k = corners.shape[0] - 1
    panels, normal = np.empty((k, 4)), np.empty((segment.shape[0], 2))
    cross = 0.0
    for e in range(elements):
        base = 4 * e
        h = lengths[e]
        position, slope = _scaled(_scale(0, h), dofs, base), _scaled(_scale(1, h), dofs, base)
        for q in range(tables.shape[1]):
            x = _point(tables[0], q, position, 0)
            y = _point(tables[0], q, position, 1)
            dx = _point(tables[1], q, slope, 0)
            dy = _point(tables[1], q, slope, 1)
            slopes[q, e, 0], slopes[q, e, 1] = dx, dy
            cross += weights[q, e] * (x * dy - y * dx)
        _membrane_vector(slopes, e, weights, tables[1], h, stiffness, kirchhoff, local)
        for i in range(8):
            membrane[base + i] += local[i]
        _element_product(bending, e, dofs, True, local)
        for i in range(8):
            bent[base + i] += local[i]
        _element_product(hessian, e, dofs, False, local)
        for i in range(8):
            area[base + i] += local[i]
        if inertial:
            _element_product(mass, e, dofs, False, local)
            for i in range(8):
                moving[base + i] += local[i]
        if loaded:
            _panel_terms(dofs, previous, traction, e, h, corners, load_tables, segment, panels,
                         normal)
            _load_vector(traction, e, h, corners, load_tables, load_weights, segment, panels,
                         normal, bubble, local)
            for i in range(8):
                load[base + i] += local[i]
    internal_squared = gradient_squared = inertia_squared = load_squared = norm_squared = 0.0
    for g in range(n):
        f = free_index[g]
        if f < 0:
            continue
        internal = membrane[g] + bent[g]
        internal_squared += internal * internal
        gradient[f] = area[g]
        gradient_squared += area[g] * area[g]
        value = internal - pressure * area[g]
        if inertial:
            inertia = mass_weight * moving[g] - predictor[g]
            inertia_squared += inertia * inertia
            value += inertia
        if loaded:
            load_squared += load[g] * load[g]
            value -= load[g]
        residual[f] = value
        norm_squared += value * value
    scale = (math.sqrt(internal_squared) + abs(pressure) * math.sqrt(gradient_squared)
             + math.sqrt(inertia_squared) + math.sqrt(load_squared))
    norm = math.sqrt(norm_squared)
    volume = 0.5 * (cross + chord)
    finite = math.isfinite(scale) and math.isfinite(volume)
    for f in range(residual.shape[0]):
        finite = finite and math.isfinite(residual[f])
    return scale, volume, norm, finite


@njit(**_JIT)
def step_tangent(dofs, previous, traction, slopes, pressure, constant, hessian, lengths,
                 weights, tables, load_weights, load_tables, segment, corners, free_index,
                 stiffness, kirchhoff):
    """The step tangent on the free dofs in band storage (`StructureSolver._tangent`)::

        K = a'(x) + constant - lambda A'' - F'(x)

    with the membrane tangent at ``slopes`` (Dx at the quadrature points), ``constant``
    (bending + c0^2 mass) and ``hessian`` (A'') already in band storage, and the load
    tangent if ``traction`` has rows; other arguments as `step_residual`.

    Returns
    -------
    band : ndarray, shape (BAND_ROWS, n_free), column-major
    """
    band = np.empty((constant.shape[1], constant.shape[0])).T
    for j in range(band.shape[1]):
        for i in range(band.shape[0]):
            band[i, j] = constant[i, j] - pressure * hessian[i, j]
    loaded = traction.shape[0] > 0
    k = corners.shape[0] - 1
    local, load = np.empty((8, 8)), np.empty((8, 8))
    density, half = np.empty((tables.shape[1], 3)), np.empty(segment.shape[0])
    panels, normal = np.empty((k, 4)), np.empty((segment.shape[0], 2))
    differences = np.empty(4)
    slope_pairs = _products(tables[1], tables[1])
    load_pairs = _products(load_tables[0], load_tables[1])
    for e in range(lengths.shape[0]):
        _membrane_matrix(slopes, e, weights, slope_pairs, lengths[e], stiffness, kirchhoff,
                         density, local)
        if loaded:
            _panel_terms(dofs, previous, traction, e, lengths[e], corners, load_tables, segment,
                         panels, normal)
            _load_matrix(traction, e, lengths[e], corners, load_tables, load_pairs, load_weights,
                         segment, panels, normal, half, differences, load)
            for i in range(8):
                for j in range(8):
                    local[i, j] -= load[i, j]
        _scatter_band(local, 4 * e, free_index, band)
    return band


@njit(**_JIT)
def roundoff_floor(band, dofs, free):
    """ROUNDOFF_FACTOR eps | |K| |x| |_2: the round-off level of the residual |R|
    (`StructureSolver._roundoff_floor`). x = ``dofs[free]`` is known to eps |x_j| per
    entry, which moves R_i by up to sum_j |K_ij| eps |x_j|; |K| is taken from the band
    matrix ``band`` (LAPACK gbsv storage, K_ij = band[2 BANDWIDTH + i - j, j])."""
    n = band.shape[1]
    kv = 2 * BANDWIDTH
    moved = np.zeros(n)
    for j in range(n):
        size = abs(dofs[free[j]])
        for i in range(max(0, j - BANDWIDTH), min(n, j + BANDWIDTH + 1)):
            moved[i] += abs(band[kv + i - j, j]) * size
    total = 0.0
    for i in range(n):
        total += moved[i] * moved[i]
    return ROUNDOFF_FACTOR * np.finfo(np.float64).eps * math.sqrt(total)


@njit(**_JIT)
def max_strain(slopes):
    """max_q |nu_q - 1|, nu = |Dx| over the points of ``slopes`` (Q, E, 2)."""
    largest = 0.0
    for q in range(slopes.shape[0]):
        for e in range(slopes.shape[1]):
            dx, dy = slopes[q, e, 0], slopes[q, e, 1]
            largest = max(largest, abs(math.sqrt(dx * dx + dy * dy) - 1.0))
    return largest


# -- banded LU (LAPACK dgbsv) -------------------------------------------------------------

@njit(inline="always", **_JIT)
def _eliminate(band, j, reach, below, multipliers):
    """Column j of the LU (`banded_solve`, after the row interchange): the multipliers
    l_ij = A[i, j] (1 / A[j, j]) of the ``below`` rows under the diagonal, stored in place
    and in ``multipliers``, and A[i, c] -= l_ij A[j, c] for the columns c = j + 1..reach
    with A[j, c] != 0 (``dger``'s test). Inlined, so a constant ``below`` gives loops of
    fixed length."""
    kv = 2 * BANDWIDTH
    inverse = 1.0 / band[kv, j]
    for p in range(below):
        multipliers[p] = band[kv + 1 + p, j] = band[kv + 1 + p, j] * inverse
    for c in range(j + 1, reach + 1):
        row = kv + j - c
        value = band[row, c]
        if value != 0.0:
            for p in range(below):
                band[row + 1 + p, c] -= multipliers[p] * value


@njit(**_JIT)
def banded_solve(band, rhs):
    """Solve A X = B in place, LAPACK ``dgbsv``'s algorithm (``dgbtf2``, ``dgbtrs``).

    LU with partial pivoting of the band matrix A with kl = ku = BANDWIDTH sub- and
    superdiagonals in ``gbsv`` storage (module docstring; the first kl rows are workspace
    for the fill-in of the row interchanges, U gets kl + ku superdiagonals): for each column
    j the pivot is the largest |A[i, j]|, i = j..j + kl (the first of equal ones), rows j
    and the pivot's are swapped over the columns the fill-in reaches, the multipliers
    l_ij = A[i, j] (1 / A[j, j]) are stored in place and the trailing block gets
    A[i, c] -= l_ij A[j, c]. Then L y = P B forward and U X = y backward,
    X[j] = (y[j] - sum_c U[j, c] X[c]) / U[j, j] (column-oriented, as ``dtbsv``).

    Parameters
    ----------
    band : ndarray, shape (BAND_ROWS, n)
        Overwritten by the factors; column-major is the fast layout (any layout gives the
        same result).
    rhs : ndarray, shape (n, m)
        B, overwritten by X.

    Returns
    -------
    info : int
        0, or j + 1 when U[j, j] is exactly zero (then ``rhs`` is not solved; a non-finite
        matrix gives a non-finite X).
    """
    n = band.shape[1]
    kl = ku = BANDWIDTH
    kv = kl + ku                                  # the diagonal's row
    for j in range(ku + 1, min(kv, n)):
        for i in range(kv - j, kl):
            band[i, j] = 0.0
    pivots = np.empty(n, dtype=np.int64)
    multipliers = np.empty(kl)
    reach = 0
    info = 0
    for j in range(n):
        if j + kv < n:
            for i in range(kl):
                band[i, j + kv] = 0.0
        below = min(kl, n - 1 - j)
        pivot, largest = 0, abs(band[kv, j])
        for p in range(1, below + 1):
            if abs(band[kv + p, j]) > largest:
                pivot, largest = p, abs(band[kv + p, j])
        pivots[j] = j + pivot
        if band[kv + pivot, j] == 0.0:
            if info == 0:
                info = j + 1
            continue
        reach = max(reach, min(j + ku + pivot, n - 1))
        if pivot != 0:
            for c in range(j, reach + 1):
                row = kv + j - c
                band[row, c], band[row + pivot, c] = band[row + pivot, c], band[row, c]
        if below == BANDWIDTH:                    # all but the last kl columns
            _eliminate(band, j, reach, BANDWIDTH, multipliers)
        elif below > 0:
            _eliminate(band, j, reach, below, multipliers)
    if info != 0:
        return info
    columns = rhs.shape[1]
    for j in range(n - 1):
        below = min(kl, n - 1 - j)
        target = pivots[j]
        if target != j:
            for r in range(columns):
                rhs[j, r], rhs[target, r] = rhs[target, r], rhs[j, r]
        for r in range(columns):
            value = rhs[j, r]
            if value != 0.0:
                for p in range(1, below + 1):
                    rhs[j + p, r] -= band[kv + p, j] * value
    for j in range(n - 1, -1, -1):            # the columns of X independently, in one sweep
        for r in range(columns):
            if rhs[j, r] != 0.0:
                rhs[j, r] /= band[kv, j]
                value = rhs[j, r]
                for i in range(j - 1, max(0, j - kv) - 1, -1):
                    rhs[i, r] -= value * band[kv + i - j, j]
    return 0


@njit(**_JIT)
def bordered_direction(band, residual, gradient, volume_error, free_index):
    """Newton direction of the saddle-point system by bordering (`StructureSolver.step`)::

        [ K    -a ] [dx     ]   [ -R    ]
        [ -a^T  0 ] [dlambda] = [ A - V ]

    K z1 = R and K z2 = a with one LU (`banded_solve`, overwrites ``band``), then
    dlambda = (a^T z1 - (A - V)) / (a^T z2) and dx = -z1 + z2 dlambda.

    Parameters
    ----------
    band : ndarray, shape (BAND_ROWS, n_free)
        K in band storage.
    residual, gradient : ndarray, shape (n_free,)
        R and a = A'(x).
    volume_error : float
        A - V.
    free_index : ndarray of int, shape (4 (E + 1),)

    Returns
    -------
    increment : ndarray, shape (4 (E + 1),)
        dx on all dofs (zero at the hinge positions).
    pressure_increment : float
    ok : bool
        False if K is singular (an exact zero pivot), z is not finite or a^T z2 is zero
        or not finite.
    """
    n = residual.shape[0]
    z = np.empty((n, 2))
    z[:, 0] = residual
    z[:, 1] = gradient
    increment = np.zeros(free_index.shape[0])
    if banded_solve(band, z) != 0:
        return increment, 0.0, False
    schur = first = 0.0
    for i in range(n):
        if not (math.isfinite(z[i, 0]) and math.isfinite(z[i, 1])):
            return increment, 0.0, False
        first += gradient[i] * z[i, 0]
        schur += gradient[i] * z[i, 1]
    if schur == 0.0 or not math.isfinite(schur):
        return increment, 0.0, False
    pressure_increment = (first - volume_error) / schur
    for g in range(free_index.shape[0]):
        f = free_index[g]
        if f >= 0:
            increment[g] = -z[f, 0] + z[f, 1] * pressure_increment
    return increment, pressure_increment, True
