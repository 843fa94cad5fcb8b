"""Compiled loops over the elements: one element's terms, and the forms' element arrays.

One element's terms (``local_*``: the membrane vector and matrix, the traction load's panel
terms, vector and matrix, the product of an element matrix with the local dofs) are
written once here and used both by the element arrays below (fields, membrane, load,
element products and panel fluxes, which :mod:`structure_node.forms`,
:mod:`structure_node.transfer` and :mod:`structure_node.hermite` call) and by the solver's
one-pass residual and tangent (:mod:`structure_node.kernels.newton_system`). Conventions
and compile options: :mod:`structure_node.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from structure_node.kernels import JIT

__all__ = [
    "element_products",
    "fields",
    "load_matrices",
    "load_vectors",
    "local_load_matrix",
    "local_load_vector",
    "local_membrane_matrix",
    "local_membrane_vector",
    "local_panel_terms",
    "local_product",
    "max_strain",
    "membrane_matrices",
    "membrane_vectors",
    "panel_fluxes",
    "point_value",
    "scaled_dofs",
    "shape_scales",
    "table_products",
    "tension",
]


# -- building blocks ---------------------------------------------------------------------

@njit(**JIT)
def shape_scales(order, h):
    """scale_order of an element of length h (module docstring), a 4-tuple."""
    if order == 0:
        return 1.0, h, 1.0, h
    inverse = 1.0 / h
    if order == 1:
        return inverse, 1.0, inverse, 1.0
    inverse_squared = 1.0 / (h * h)
    return inverse_squared, inverse, inverse_squared, inverse


@njit(**JIT)
def scaled_dofs(scale, vector, base):
    """The 8 scaled local dofs scale[a] vector[base + 2 a + k], i = 2 a + k, a tuple (the
    factors of `point_value` that do not depend on the point, formed once per element)."""
    return (scale[0] * vector[base], scale[0] * vector[base + 1],
            scale[1] * vector[base + 2], scale[1] * vector[base + 3],
            scale[2] * vector[base + 4], scale[2] * vector[base + 5],
            scale[3] * vector[base + 6], scale[3] * vector[base + 7])


@njit(**JIT)
def point_value(table, q, scaled, k):
    """sum_a table[q, a] scaled[2 a + k]: component k at point q of the field whose
    `scaled_dofs` local dofs are ``scaled``."""
    return (table[q, 0] * scaled[k] + table[q, 1] * scaled[2 + k]
            + table[q, 2] * scaled[4 + k] + table[q, 3] * scaled[6 + k])


@njit(**JIT)
def _combined(first, second, sign, base):
    """The 8 local dofs of first + sign * second from global dof ``base`` on, a tuple."""
    return (first[base] + sign * second[base], first[base + 1] + sign * second[base + 1],
            first[base + 2] + sign * second[base + 2], first[base + 3] + sign * second[base + 3],
            first[base + 4] + sign * second[base + 4], first[base + 5] + sign * second[base + 5],
            first[base + 6] + sign * second[base + 6], first[base + 7] + sign * second[base + 7])


@njit(**JIT)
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


@njit(**JIT)
def local_product(stacked, e, dofs, relative, out):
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


@njit(**JIT)
def table_products(first, second):
    """products[q, a, b] = first[q, a] second[q, b] of two tables (P, 4): the element
    matrices' integrands that only depend on the rule, formed once per kernel call."""
    products = np.empty((first.shape[0], 4, 4))
    for q in range(first.shape[0]):
        for a in range(4):
            for b in range(4):
                products[q, a, b] = first[q, a] * second[q, b]
    return products


@njit(**JIT)
def local_membrane_vector(slopes, e, weights, table, h, stiffness, kirchhoff, out):
    """out (8,) = element vector of (f(|Dx|) Dx, Dw) on element e:
    sum_q hat_1[q, a] w_q f(nu_q) Dx_k(q), times scale_1[a]."""
    scale = shape_scales(1, h)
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


@njit(**JIT)
def local_membrane_matrix(slopes, e, weights, pairs, h, stiffness, kirchhoff, density, out):
    """out (8, 8) = element matrix of (C Du, Dw), C = f I + g Dx Dx^T:
    sum_q hat_1[q, a] hat_1[q, b] w_q C_km(q), times scale_1[a] scale_1[b] (symmetric);
    ``pairs`` = `table_products` (hat_1, hat_1), ``density`` (Q, 3) is workspace for w C_xx,
    w C_xy, w C_yy."""
    scale = shape_scales(1, h)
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

@njit(**JIT)
def local_panel_terms(dofs, previous, traction, e, h, corners, tables, segment, panels, normal):
    """Panel geometry and traction of element e, and J D xbar at its load points.

    With k = len(corners) - 1 panels per element, panel l runs from X_l to X_{l+1}
    (X_l = x at xi = l / k, ``corners`` = hat_0 there), e_l = X_{l+1} - X_l, h_l = |e_l|,
    nu_l = J e_l and tau_l = (T_j + T_{j+1}) / 2 . nu_l / h_l with j = k e + l. Fills
    ``panels[l] = (e_x, e_y, h_l, tau_l)`` and ``normal[q] = J D xbar(q)``,
    D xbar = D (x + x_n) / 2, at the load points (``tables``: the load rule's).
    """
    k = corners.shape[0] - 1
    base = 4 * e
    position = scaled_dofs(shape_scales(0, h), dofs, base)
    start_x = point_value(corners, 0, position, 0)
    start_y = point_value(corners, 0, position, 1)
    for panel in range(k):
        end_x = point_value(corners, panel + 1, position, 0)
        end_y = point_value(corners, panel + 1, position, 1)
        ex, ey = end_x - start_x, end_y - start_y
        length = math.hypot(ex, ey)
        j = k * e + panel
        mean_x = 0.5 * (traction[j, 0] + traction[j + 1, 0])
        mean_y = 0.5 * (traction[j, 1] + traction[j + 1, 1])
        panels[panel, 0], panels[panel, 1], panels[panel, 2] = ex, ey, length
        panels[panel, 3] = (mean_x * ey + mean_y * -ex) / length
        start_x, start_y = end_x, end_y
    mean = scaled_dofs(shape_scales(1, h), _combined(dofs, previous, 1.0, base), 0)
    for q in range(segment.shape[0]):
        normal[q, 0] = 0.5 * point_value(tables[1], q, mean, 1)
        normal[q, 1] = -(0.5 * point_value(tables[1], q, mean, 0))


@njit(**JIT)
def local_load_vector(traction, e, h, corners, tables, weights, segment, panels, normal,
                      bubble, out):
    """out (8,) = element vector of the load f on element e (after `local_panel_terms`):

        f = sum_l [N(s_l) c0_l + N(s_{l+1}) c1_l] + sum_l tau_l int_l N J D xbar ds,
        c0_l = h_l (2 T_j + T_{j+1}) / 6 - tau_l nu_l / 2,
        c1_l = h_l (T_j + 2 T_{j+1}) / 6 - tau_l nu_l / 2.
    """
    k = corners.shape[0] - 1
    scale = shape_scales(0, h)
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


@njit(**JIT)
def local_load_matrix(traction, e, h, corners, tables, pairs, weights, segment, panels,
                      normal, half, differences, out):
    """out (8, 8) = element matrix of df/dx on element e (traction fixed; after
    `local_panel_terms`). With t_l = e_l / h_l and de_l/du_b = N_b(s_{l+1}) - N_b(s_l) =: d_lb,

        d tau / d e = (J^T Tbar - tau t) / h,    d (tau nu) / d e = nu (d tau/d e)^T + tau J,
        df_a/du_b = sum_l d_lb [N_a(s_l) D0_l + N_a(s_{l+1}) D1_l]           (end points)
                  + sum_q N_a D N_b w_q tau_l(q) J / 2                       (bubble, D xbar)
                  + sum_l M_la (d tau_l / d e)^T d_lb                        (bubble, tau)

    with D0 = (2 T_j + T_{j+1}) / 6 t^T - d(tau nu)/de / 2, D1 likewise with
    (T_j + 2 T_{j+1}) / 6, and M_la = int_l N_a J D xbar ds (the load points are ordered
    by sub-interval, Q of each). ``pairs`` = `table_products` (hat_0, hat_1) of the load rule;
    ``half`` (k Q,) and ``differences`` (4,) are workspace for w_q tau_l(q) / 2 and d_lb.
    """
    k = corners.shape[0] - 1
    points = segment.shape[0]
    per_panel = points // k
    position, slope = shape_scales(0, h), shape_scales(1, h)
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

@njit(**JIT)
def fields(table, order, lengths, dofs):
    """D^order x at the points of ``table`` (P, 4) on every element, (P, E, 2).

    D^j x(q) = sum_a hat_j[q, a] scale_j[a] u_a (module docstring).
    """
    out = np.empty((table.shape[0], lengths.shape[0], 2))
    for e in range(lengths.shape[0]):
        scaled = scaled_dofs(shape_scales(order, lengths[e]), dofs, 4 * e)
        for q in range(table.shape[0]):
            out[q, e, 0] = point_value(table, q, scaled, 0)
            out[q, e, 1] = point_value(table, q, scaled, 1)
    return out


@njit(**JIT)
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
        local_membrane_vector(slopes, e, weights, table, lengths[e], stiffness, kirchhoff, local)
        for i in range(8):
            out[i // 2, e, i % 2] = local[i]
    return out


@njit(**JIT)
def membrane_matrices(slopes, weights, table, lengths, stiffness, kirchhoff):
    """Element matrices (4, 4, E, 2, 2) of the membrane tangent (C Du, Dw),
    C = f I + g Dx Dx^T (arguments as `membrane_vectors`)."""
    out = np.empty((4, 4, lengths.shape[0], 2, 2))
    local, density = np.empty((8, 8)), np.empty((table.shape[0], 3))
    pairs = table_products(table, table)
    for e in range(lengths.shape[0]):
        local_membrane_matrix(slopes, e, weights, pairs, lengths[e], stiffness, kirchhoff,
                              density, local)
        for i in range(8):
            for j in range(8):
                out[i // 2, j // 2, e, i % 2, j % 2] = local[i, j]
    return out


@njit(**JIT)
def element_products(stacked, dofs, relative):
    """Global vector sum_e K_e u_e of the element matrices ``stacked`` (E, 8, 8) (rows
    and columns i = 2 a + k); ``relative``: each element's positions relative to its first
    node (exact for matrices that annihilate translations, with the round-off of the
    relative positions)."""
    out = np.zeros(dofs.shape[0])
    local = np.empty(8)
    for e in range(stacked.shape[0]):
        local_product(stacked, e, dofs, relative, local)
        for i in range(8):
            out[4 * e + i] += local[i]
    return out


@njit(**JIT)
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
        local_panel_terms(dofs, previous, traction, e, lengths[e], corners, tables, segment,
                          panels, normal)
        local_load_vector(traction, e, lengths[e], corners, tables, weights, segment, panels,
                          normal, bubble, local)
        for i in range(8):
            out[i // 2, e, i % 2] = local[i]
    return out


@njit(**JIT)
def load_matrices(dofs, previous, traction, lengths, corners, tables, weights, segment):
    """Element matrices (4, 4, E, 2, 2) of the load tangent df/dx (traction fixed),
    arguments as `load_vectors`."""
    k = corners.shape[0] - 1
    out = np.empty((4, 4, lengths.shape[0], 2, 2))
    panels, normal = np.empty((k, 4)), np.empty((segment.shape[0], 2))
    half, local, differences = np.empty(segment.shape[0]), np.empty((8, 8)), np.empty(4)
    pairs = table_products(tables[0], tables[1])
    for e in range(lengths.shape[0]):
        local_panel_terms(dofs, previous, traction, e, lengths[e], corners, tables, segment,
                          panels, normal)
        local_load_matrix(traction, e, lengths[e], corners, tables, pairs, weights, segment,
                          panels, normal, half, differences, local)
        for i in range(8):
            for j in range(8):
                out[i // 2, j // 2, e, i % 2, j % 2] = local[i, j]
    return out


@njit(**JIT)
def panel_fluxes(dofs, previous, velocity, older, c2, lengths, tables, weights, segment,
                 panels):
    """Panel fluxes F_j = int_j v x D xbar ds, (k E,) in the order of s, plus with
    c2 != 0 (BDF2) c2 int_j (x_n - x_{n-1}) x D (x_{n+1} - x_{n-1}) / 2 ds
    (`InterfaceTransfer.panel_flux`); ``panels`` = k, the rest as `load_vectors`,
    ``velocity`` v and ``older`` x_{n-1}."""
    out = np.zeros(panels * lengths.shape[0])
    for e in range(lengths.shape[0]):
        base = 4 * e
        position, slope = shape_scales(0, lengths[e]), shape_scales(1, lengths[e])
        mean = moved = spread = scaled_dofs(slope, _combined(dofs, previous, 1.0, base), 0)
        if c2 != 0.0:
            moved = scaled_dofs(position, _combined(previous, older, -1.0, base), 0)
            spread = scaled_dofs(slope, _combined(dofs, older, -1.0, base), 0)
        local_velocity = scaled_dofs(position, velocity, base)
        for q in range(segment.shape[0]):
            vx = point_value(tables[0], q, local_velocity, 0)
            vy = point_value(tables[0], q, local_velocity, 1)
            mx = 0.5 * point_value(tables[1], q, mean, 0)
            my = 0.5 * point_value(tables[1], q, mean, 1)
            cross = vx * my - vy * mx
            if c2 != 0.0:
                moved_x = point_value(tables[0], q, moved, 0)
                moved_y = point_value(tables[0], q, moved, 1)
                spread_x = 0.5 * point_value(tables[1], q, spread, 0)
                spread_y = 0.5 * point_value(tables[1], q, spread, 1)
                cross = cross + c2 * (moved_x * spread_y - moved_y * spread_x)
            out[panels * e + segment[q]] += weights[q, e] * cross
    return out


@njit(**JIT)
def max_strain(slopes):
    """max_q |nu_q - 1|, nu = |Dx| over the points of ``slopes`` (Q, E, 2)."""
    largest = 0.0
    for q in range(slopes.shape[0]):
        for e in range(slopes.shape[1]):
            dx, dy = slopes[q, e, 0], slopes[q, e, 1]
            largest = max(largest, abs(math.sqrt(dx * dx + dy * dy) - 1.0))
    return largest
