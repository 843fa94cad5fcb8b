"""Compiled Stokes collocation rows: V_s formed and (c + K_s) u applied in one pass.

The numerical work of :func:`fluid_node.operators.stokes_collocation_system` over the
(target, panel) pairs, on one thread (:func:`stokes_rows`) or with the rows shared among
numba's threads (:func:`stokes_rows_threaded`, the same result bit for bit). The formulas
are those of :mod:`fluid_node.panel_integrals` (its module docstring: the local coordinates
a, b, u0, u1, theta, log r^2, the moments A_m, B_m, the frame parts tt, tn, nn with their
signs and factors), evaluated in the same order of operations, and they are combined as
the numpy assembly built from those integrals does (kept as the reference of the tests,
tests/unit/fluid/stokes_reference.py): the Stokeslet against the shape functions N0, N1
into the nodal (or split) columns, the stresslet contracted with the velocity (q fields,
plus the normal bubbles) without forming K_s, and the free term c = -sum_k (K_s)_ik
acting on the velocity at the target.

Layout
------
For every target row the panels are taken in chunks of ``CHUNK``, each in a few passes
over flat work rows ``STRIDE`` apart (a compile-time distance, so that the compiler sees
that the rows do not overlap and vectorises the arithmetic; not a multiple of 512, so that
the rows do not alias in the caches), the calls to ``math.log`` and ``math.atan2`` in
loops of their own:

1. the local coordinates a, b, r0^2, r1^2 and theta = atan2(b h, b^2 + u0 u1) of the
   chunk's panels, theta by the series of atan to z^13 where the panel is seen under a
   small angle (b^2 + u0 u1 > 0 and |tan theta| <= 1/16: truncation below 1e-18 relative;
   with the quotient's rounding error carried, it rounds as atan2 does but vectorises)
   and theta = 0 where b = 0;
2. math.atan2 for the other panels, and the exact rules of
   :func:`fluid_node.panel_integrals.panel_moments` (a node target's own two panels:
   a = 0 or h, b = 0; a point target's own panel: b = 0; theta = 0 there);
3. log r0^2 and log r1^2 (0 where r^2 = 0);
4. the moments and their combinations (Stokeslet at N0 and N1, stresslet frames against
   the zeroth moment and against the N1 combination, the bubble's stresslet);
5. V_s at the chunk's nodal columns, and the sums of the stresslet over the chunk (those
   of the free term in four partial sums, panels j mod 4, so that four chains of
   additions run at once).

:func:`stokes_border` sets the border of the bordered system of
:class:`fluid_node.models.StokesFlow` around V_s; :func:`stokes_system` makes the whole
system and its right-hand side in one call on one thread, as a solve of a pancake's size
needs it (one call instead of the rows' and the border's with their argument handling: 14
us less at 70 panels). The functions share one module because numba's cache notices a
change of the calling function's own file only, not of the files of the functions it
calls (a split would let a stale compiled caller outlive a change).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["stokes_rows", "stokes_rows_threaded", "stokes_border", "stokes_system", "CHUNK",
           "STRIDE"]

CHUNK = 512
"""Panels per pass of :func:`stokes_rows` (the length of the work rows)."""

STRIDE = 520
"""Distance of the work rows (CHUNK + 1 values needed; 4160 bytes, not a multiple of 4096)."""

_SMALL_ANGLE = 0.0625
"""|tan theta| up to which theta is the series (pass 1)."""

# atan z = z + z^3 (-1/3 + z^2 (1/5 - ...)): the coefficients of z^3 ... z^13
_ATAN3, _ATAN5, _ATAN7 = -1.0 / 3.0, 1.0 / 5.0, -1.0 / 7.0
_ATAN9, _ATAN11, _ATAN13 = 1.0 / 9.0, -1.0 / 11.0, 1.0 / 13.0

_SPLIT = 134217729.0
"""2^27 + 1: Dekker's splitting of a double into two halves of 26 bits."""

_INV_PI = 1.0 / math.pi

# Rows of the per-panel constants (one row of ``STRIDE`` per quantity, a chunk per row of
# the array): start node, tangent, normal, h, 1 / h and the products t_x t_x, t_x t_y,
# t_y t_y, of which the frames are made: with n = (t_y, -t_x) the frame parts (tt, tn, nn)
# are (t_x t_x, 2 t_x t_y, t_y t_y) at the component pair xx, (t_x t_y, t_y t_y - t_x t_x,
# -t_x t_y) at xy and (t_y t_y, -2 t_x t_y, t_x t_x) at yy, the numpy products exactly.
_PX, _PY, _TX, _TY, _NX, _NY, _H, _INV_H, _XX, _XY, _YY = (r * STRIDE for r in range(11))
_PANEL_ROWS = 11

# Rows of the work buffer of one chunk: a, b, theta, r0^2, r1^2, log r0^2, log r1^2; the
# Stokeslet's start values (xx, xy, yy) and its end values, the latter one place to the
# right (position j + 1 holds panel j's, position 0 the previous panel's); the stresslet
# frames against the zeroth moments (m) and against S_1 (l), pairs xx, xy, yy; the
# bubble's stresslet (x, y).
_A, _B, _THETA, _R0, _R1, _L0, _L1 = (r * STRIDE for r in range(7))
_S0, _S1, _M, _L, _W = (r * STRIDE for r in (7, 10, 13, 16, 19))
_WORK_ROWS = 21


@numba.njit(cache=True, error_model="numpy")
def _panel_constants(nodes, tangents, normals, lengths):
    """The per-panel constants (rows above), (chunks, _PANEL_ROWS * STRIDE)."""
    n = lengths.shape[0]
    chunks = (n + CHUNK - 1) // CHUNK
    out = np.zeros((chunks, _PANEL_ROWS * STRIDE))
    for p in range(n):
        g = out[p // CHUNK]
        j = p % CHUNK
        t_x, t_y = tangents[p, 0], tangents[p, 1]
        g[_PX + j], g[_PY + j] = nodes[p, 0], nodes[p, 1]
        g[_TX + j], g[_TY + j] = t_x, t_y
        g[_NX + j], g[_NY + j] = normals[p, 0], normals[p, 1]
        g[_H + j] = lengths[p]
        g[_INV_H + j] = 1.0 / lengths[p]
        g[_XX + j] = t_x * t_x
        g[_XY + j] = t_x * t_y
        g[_YY + j] = t_y * t_y
    return out


@numba.njit(cache=True, error_model="numpy")
def _coordinates(g, w, x, y, length):
    """Pass 1: a, b, r0^2, r1^2 and theta (NaN where the series does not apply)."""
    for j in range(length):
        h = g[_H + j]
        dx = x - g[_PX + j]
        dy = y - g[_PY + j]
        a = dx * g[_TX + j] + dy * g[_TY + j]
        b = dx * g[_NX + j] + dy * g[_NY + j]
        u0 = -a
        u1 = h - a
        b_sq = b * b
        num = b * h
        den = b_sq + u0 * u1
        # atan z, z = num / den, to the rounding of the last addition (as atan2): the
        # quotient's rounding error dz = (num - z den) / den from Dekker's exact product
        # z den = p + p_err, added with the slope 1 - z^2 of atan
        z = num / den
        z_split = _SPLIT * z
        z_hi = z_split - (z_split - z)
        z_lo = z - z_hi
        den_split = _SPLIT * den
        den_hi = den_split - (den_split - den)
        den_lo = den - den_hi
        p = z * den
        p_err = ((z_hi * den_hi - p) + z_hi * den_lo + z_lo * den_hi) + z_lo * den_lo
        dz = ((num - p) - p_err) / den
        z_sq = z * z
        poly = _ATAN11 + z_sq * _ATAN13
        poly = _ATAN9 + z_sq * poly
        poly = _ATAN7 + z_sq * poly
        poly = _ATAN5 + z_sq * poly
        poly = _ATAN3 + z_sq * poly
        series = (den > 0.0) & (abs(num) <= _SMALL_ANGLE * den)
        theta = z + (z * z_sq * poly + dz * (1.0 - z_sq)) if series else np.nan
        w[_A + j] = a
        w[_B + j] = b
        w[_R0 + j] = u0 * u0 + b_sq
        w[_R1 + j] = u1 * u1 + b_sq
        w[_THETA + j] = 0.0 if b == 0.0 else theta


@numba.njit(cache=True, error_model="numpy")
def _angles(g, w, length):
    """Pass 2: theta = atan2(b h, b^2 + u0 u1) where pass 1 left NaN."""
    for j in range(length):
        if w[_THETA + j] != w[_THETA + j]:
            a, b, h = w[_A + j], w[_B + j], g[_H + j]
            w[_THETA + j] = math.atan2(b * h, b * b + (-a) * (h - a))


@numba.njit(cache=True, error_model="numpy")
def _on_the_line(g, w, j, a):
    """Exact local coordinates of a target on panel j's line: a, b = 0, theta = 0."""
    u0, u1 = -a, g[_H + j] - a
    w[_A + j] = a
    w[_B + j] = 0.0
    w[_THETA + j] = 0.0
    w[_R0 + j] = u0 * u0 + 0.0
    w[_R1 + j] = u1 * u1 + 0.0


@numba.njit(cache=True, error_model="numpy")
def _logs(w, length):
    """Pass 3: log r0^2 and log r1^2, 0 where r^2 = 0."""
    for j in range(length):
        r_sq = w[_R0 + j]
        w[_L0 + j] = 0.0 if r_sq == 0.0 else math.log(r_sq)
    for j in range(length):
        r_sq = w[_R1 + j]
        w[_L1 + j] = 0.0 if r_sq == 0.0 else math.log(r_sq)


@numba.njit(cache=True, error_model="numpy")
def _moments(g, w, length):
    """Pass 4: the moments (panel_integrals.stokes_moments) and their combinations."""
    for j in range(length):
        a, b, theta = w[_A + j], w[_B + j], w[_THETA + j]
        h, ih = g[_H + j], g[_INV_H + j]
        u0, u1 = -a, h - a
        b_sq = b * b
        r0_sq, r1_sq = w[_R0 + j], w[_R1 + j]
        log0, log1 = w[_L0 + j], w[_L1 + j]
        inv0 = 0.0 if r0_sq == 0.0 else 1.0 / r0_sq
        inv1 = 0.0 if r1_sq == 0.0 else 1.0 / r1_sq
        dlog = log1 - log0
        dinv = inv1 - inv0
        log_zeroth = 0.5 * (u1 * log1 - u0 * log0) - h + b * theta
        log_first = 0.25 * (r1_sq * log1 - r0_sq * log0 - (u1 * u1 - u0 * u0))
        b_a1 = 0.5 * b * dlog
        a2 = h - b * theta
        a3 = 0.5 * (u1 * u1 - u0 * u0) - b * b_a1
        b3_b0 = 0.5 * theta + 0.5 * b * (u1 * inv1 - u0 * inv0)
        b2_b1 = -0.5 * b * b * dinv
        b_b2 = theta - b3_b0
        b_b3 = b_a1 - b * b2_b1
        # the Stokeslet against N0, N1 (panel_integrals.stokes_single_integrals: the parts
        # log, tt, tn, nn with the signs -, +, -, +; N1 = (first + a zeroth) / h,
        # N0 = zeroth - N1)
        log_1 = (log_first + a * log_zeroth) * ih
        log_0 = log_zeroth - log_1
        tt_1 = (a3 + a * a2) * ih
        tt_0 = a2 - tt_1
        tn_1 = (b * a2 + a * b_a1) * ih
        tn_0 = b_a1 - tn_1
        nn_1 = (b * b_a1 + a * (b * theta)) * ih
        nn_0 = b * theta - nn_1
        xx, xy, yy = g[_XX + j], g[_XY + j], g[_YY + j]
        xy2 = xy + xy
        yx = yy - xx
        w[_S0 + j] = tt_0 * xx - tn_0 * xy2 + nn_0 * yy - log_0
        w[_S0 + STRIDE + j] = tt_0 * xy - tn_0 * yx + nn_0 * -xy
        w[_S0 + 2 * STRIDE + j] = tt_0 * yy - tn_0 * -xy2 + nn_0 * xx - log_0
        w[_S1 + j + 1] = tt_1 * xx - tn_1 * xy2 + nn_1 * yy - log_1
        w[_S1 + STRIDE + j + 1] = tt_1 * xy - tn_1 * yx + nn_1 * -xy
        w[_S1 + 2 * STRIDE + j + 1] = tt_1 * yy - tn_1 * -xy2 + nn_1 * xx - log_1
        # the stresslet (panel_integrals.stokes_moments, double parts; DOUBLE_FACTORS in
        # the frames): sum_k int K N_k u_k = m u_j + l (u_{j+1} - u_j) / h, m and l the
        # frames against the zeroth moments and against S_1 = first + a zeroth
        z_tt, z_tn, z_nn = b_b2, b2_b1, b3_b0
        first_tt, first_tn, first_nn = b_b3, b * b_b2, b * b2_b1
        s_tt = first_tt + a * z_tt
        s_tn = first_tn + a * z_tn
        s_nn = first_nn + a * z_nn
        # the frames times DOUBLE_FACTORS (1/pi, -1/pi, 1/pi)
        d_xx, d_xy, d_yy = _INV_PI * xx, _INV_PI * xy, _INV_PI * yy
        c_xx, c_xy, c_yy = -_INV_PI * xy2, -_INV_PI * yx, -_INV_PI * -xy2
        q_xx, q_xy, q_yy = _INV_PI * yy, _INV_PI * -xy, _INV_PI * xx
        w[_M + j] = z_tt * d_xx + z_tn * c_xx + z_nn * q_xx
        w[_M + STRIDE + j] = z_tt * d_xy + z_tn * c_xy + z_nn * q_xy
        w[_M + 2 * STRIDE + j] = z_tt * d_yy + z_tn * c_yy + z_nn * q_yy
        w[_L + j] = s_tt * d_xx + s_tn * c_xx + s_nn * q_xx
        w[_L + STRIDE + j] = s_tt * d_xy + s_tn * c_xy + s_nn * q_xy
        w[_L + 2 * STRIDE + j] = s_tt * d_yy + s_tn * c_yy + s_nn * q_yy
        # the bubble 6 s (h - s) / h^2 = 6 (S_1 / h - S_2 / h^2), S_2 = second
        # + a (first + S_1) (second: panel_integrals.stokes_double_second_moments)
        # (its tt part vanishes: tt n = t (t . n) = 0; tn n = t, nn n = n)
        w_tn = 6.0 * ih * (s_tn - (b * b_b3 + a * (first_tn + s_tn)) * ih)
        w_nn = 6.0 * ih * (s_nn - (b_sq * b_b2 + a * (first_nn + s_nn)) * ih)
        w[_W + j] = (w_nn * g[_NX + j] - w_tn * g[_TX + j]) * _INV_PI
        w[_W + STRIDE + j] = (w_nn * g[_NY + j] - w_tn * g[_TY + j]) * _INV_PI


@numba.njit(cache=True, error_model="numpy")
def _nodal_columns(w, x_x, x_y, y_x, y_y, skip, scale):
    """Pass 5: V_s at the chunk's nodes (x_x: the x row at the x columns, ...), from the
    ``skip``-th on: the start value of panel j plus the end value of panel j - 1, times
    ``scale``."""
    for j in range(skip, x_x.shape[0]):
        x_x[j] = (w[_S0 + j] + w[_S1 + j]) * scale
        x_y[j] = (w[_S0 + STRIDE + j] + w[_S1 + STRIDE + j]) * scale
        y_x[j] = (w[_S0 + STRIDE + j] + w[_S1 + STRIDE + j]) * scale
        y_y[j] = (w[_S0 + 2 * STRIDE + j] + w[_S1 + 2 * STRIDE + j]) * scale


@numba.njit(cache=True, error_model="numpy")
def _stresslet_sums(w, start_x, start_y, slope_x, slope_y, beta, first, length, with_bubble,
                    k_x, k_y):
    """Pass 5: K_s u of the chunk's panels first .. first + length - 1 added to ``k_x``,
    ``k_y`` (q,): m u_j + l (u_{j+1} - u_j) / h_j, with the start velocities and slopes
    (q, n), plus the bubbles' stresslet times their amplitudes ``beta`` (q, n)."""
    for v in range(k_x.shape[0]):
        total_x = k_x[v]
        total_y = k_y[v]
        for j in range(length):
            p = first + j
            m_xx, m_xy, m_yy = w[_M + j], w[_M + STRIDE + j], w[_M + 2 * STRIDE + j]
            l_xx, l_xy, l_yy = w[_L + j], w[_L + STRIDE + j], w[_L + 2 * STRIDE + j]
            u_x, u_y, d_x, d_y = start_x[v, p], start_y[v, p], slope_x[v, p], slope_y[v, p]
            total_x += m_xx * u_x + m_xy * u_y + l_xx * d_x + l_xy * d_y
            total_y += m_xy * u_x + m_yy * u_y + l_xy * d_x + l_yy * d_y
        if with_bubble:
            for j in range(length):
                total_x += w[_W + j] * beta[v, first + j]
                total_y += w[_W + STRIDE + j] * beta[v, first + j]
        k_x[v] = total_x
        k_y[v] = total_y


@numba.njit(cache=True, error_model="numpy")
def _row_sum(values):
    """sum_j values[j] in four partial sums (j mod 4, added pairwise at the end) instead
    of one chain of additions, so that four run at once: the free term's sums over the
    chunk's panels."""
    quads = values.shape[0] - values.shape[0] % 4
    s0 = s1 = s2 = s3 = 0.0
    for j in range(0, quads, 4):
        s0 += values[j]
        s1 += values[j + 1]
        s2 += values[j + 2]
        s3 += values[j + 3]
    for j in range(quads, values.shape[0]):
        s0 += values[j]
    return (s0 + s1) + (s2 + s3)


@numba.njit(cache=True, error_model="numpy")
def stokes_rows(nodes, tangents, normals, lengths, row_nodes, point_panel, point_fraction,
                split_node, split_panel, velocity, bubble, scale, single, applied):
    """Set V_s and (c + K_s) u at the rows of the node targets and the panel points.

    Parameters
    ----------
    nodes, tangents, normals : (n, 2) the panels' start nodes, unit tangents and outward
        normals; lengths : (n,).
    row_nodes : (m,) int, the nodes of the first m rows.
    point_panel, point_fraction : (p,) the panel and the fraction of its length of each
        of the last p rows.
    split_node, split_panel : (k,) int, the split nodes and the panel (node or node - 1)
        whose value at the node is the extra unknown
        (:func:`fluid_node.operators.stokes_collocation_system`).
    velocity : (n, 2, q) nodal velocities; bubble : (n, q) the panels' normal bubble
        amplitudes, or (n, 0) for none.
    scale : 1 / (4 pi mu), applied to V_s.
    single : (2r, 2n + 2k), r = m + p, or larger: its leading (2r, 2n + 2k) block set to
        V_s, component-major (rows x then y at the r targets; columns x, y at the n nodes,
        then x, y of the k split values), the other entries left as they are.
    applied : (2r, q): set to (c + K_s) u, the free term c being minus the row sums of
        K_s, acting on the velocity at the target (at a panel point the P1 interpolant
        plus the bubble).

    Returns
    -------
    0, or (nothing set) the position 1, 2, 3, 4 of the first of row_nodes, point_panel,
    split_node, split_panel with an index outside [0, n).
    """
    bad = _bad_index(lengths.shape[0], row_nodes, point_panel, split_node, split_panel)
    if bad:
        return bad
    constants, velocity_parts = _prepare(nodes, tangents, normals, lengths, velocity, bubble)
    _rows(0, row_nodes.shape[0] + point_panel.shape[0], nodes, tangents, normals, lengths,
          row_nodes, point_panel, point_fraction, split_node, split_panel, velocity, bubble,
          scale, single, applied, constants, velocity_parts)
    return 0


@numba.njit(cache=True, error_model="numpy", parallel=True)
def stokes_rows_threaded(nodes, tangents, normals, lengths, row_nodes, point_panel,
                         point_fraction, split_node, split_panel, velocity, bubble, scale,
                         single, applied, blocks):
    """:func:`stokes_rows` with its rows in ``blocks`` contiguous blocks shared among
    numba's threads. Every row is computed by the same operations as in
    :func:`stokes_rows`, so that the result is the same, bit for bit."""
    bad = _bad_index(lengths.shape[0], row_nodes, point_panel, split_node, split_panel)
    if bad:
        return bad
    constants, velocity_parts = _prepare(nodes, tangents, normals, lengths, velocity, bubble)
    count = row_nodes.shape[0] + point_panel.shape[0]
    for block in numba.prange(blocks):
        _rows(block * count // blocks, (block + 1) * count // blocks, nodes, tangents,
              normals, lengths, row_nodes, point_panel, point_fraction, split_node,
              split_panel, velocity, bubble, scale, single, applied, constants,
              velocity_parts)
    return 0


@numba.njit(cache=True, error_model="numpy")
def _bad_index(n, row_nodes, point_panel, split_node, split_panel):
    """0, or the position 1, 2, 3, 4 of the first of the index arrays with an index
    outside [0, n)."""
    for position, index in enumerate((row_nodes, point_panel, split_node, split_panel)):
        for value in index:
            if not 0 <= value < n:
                return position + 1
    return 0


@numba.njit(cache=True, error_model="numpy")
def _prepare(nodes, tangents, normals, lengths, velocity, bubble):
    """The per-panel constants, and the velocity at the panel starts, its slope
    (u_{j+1} - u_j) / h_j and the bubble amplitudes, each (q, n): x, y, slope x, slope y,
    bubble."""
    n = lengths.shape[0]
    q = velocity.shape[2]
    with_bubble = bubble.shape[1] > 0
    constants = _panel_constants(nodes, tangents, normals, lengths)
    parts = np.zeros((5, q, n))
    for j in range(n):
        following = j + 1 if j + 1 < n else 0
        for v in range(q):
            parts[0, v, j] = velocity[j, 0, v]
            parts[1, v, j] = velocity[j, 1, v]
            parts[2, v, j] = (velocity[following, 0, v] - velocity[j, 0, v]) / lengths[j]
            parts[3, v, j] = (velocity[following, 1, v] - velocity[j, 1, v]) / lengths[j]
            if with_bubble:
                parts[4, v, j] = bubble[j, v]
    return constants, parts


@numba.njit(cache=True, error_model="numpy")
def _rows(first_row, last_row, nodes, tangents, normals, lengths, row_nodes, point_panel,
          point_fraction, split_node, split_panel, velocity, bubble, scale, single, applied,
          constants, velocity_parts):
    """Rows first_row .. last_row - 1 of :func:`stokes_rows`, with work buffers of their
    own (``constants`` and ``velocity_parts`` from :func:`_prepare`)."""
    n = lengths.shape[0]
    q = velocity.shape[2]
    with_bubble = bubble.shape[1] > 0
    m = row_nodes.shape[0]
    count = m + point_panel.shape[0]
    k = split_node.shape[0]
    chunks = constants.shape[0]
    start_x, start_y = velocity_parts[0], velocity_parts[1]
    slope_x, slope_y, beta = velocity_parts[2], velocity_parts[3], velocity_parts[4]
    w = np.zeros(_WORK_ROWS * STRIDE)
    k_x, k_y = np.empty(q), np.empty(q)
    at_target = np.empty((2, q))
    first_start = np.empty(3)  # panel 0's start values (node 0 needs panel n - 1's end)
    split_start = np.empty((k, 3))  # at the split nodes: the start value of their panel
    split_end = np.empty((k, 3))  # and the end value of the previous panel
    for row in range(first_row, last_row):
        if row < m:
            own_start = row_nodes[row]
            own_end = own_start - 1 if own_start > 0 else n - 1
            on_panel = -1
            x, y = nodes[own_start, 0], nodes[own_start, 1]
        else:
            on_panel = point_panel[row - m]
            own_start, own_end = -1, -1
            along = point_fraction[row - m] * lengths[on_panel]
            x = nodes[on_panel, 0] + along * tangents[on_panel, 0]
            y = nodes[on_panel, 1] + along * tangents[on_panel, 1]
        x_row = single[row]
        y_row = single[count + row]
        sum_xx = 0.0
        sum_xy = 0.0
        sum_yy = 0.0
        k_x[:] = 0.0
        k_y[:] = 0.0
        for chunk in range(chunks):
            g = constants[chunk]
            first = chunk * CHUNK
            length = min(CHUNK, n - first)
            _coordinates(g, w, x, y, length)
            _angles(g, w, length)
            if first <= on_panel < first + length:
                _on_the_line(g, w, on_panel - first, w[_A + on_panel - first])
            if first <= own_start < first + length:
                _on_the_line(g, w, own_start - first, 0.0)
            if first <= own_end < first + length:
                _on_the_line(g, w, own_end - first, lengths[own_end])
            _logs(w, length)
            # V_s: position 0 of the end values takes the previous chunk's last panel's
            for c in range(3):
                w[_S1 + c * STRIDE] = w[_S1 + c * STRIDE + CHUNK] if chunk else 0.0
            _moments(g, w, length)
            last = first + length
            _nodal_columns(w, x_row[first:last], x_row[n + first:n + last], y_row[first:last],
                           y_row[n + first:n + last], 1 if chunk == 0 else 0, scale)
            if chunk == 0:
                for c in range(3):
                    first_start[c] = w[_S0 + c * STRIDE]
            for e in range(k):
                node = split_node[e]
                if first <= node < first + length:
                    for c in range(3):
                        split_start[e, c] = w[_S0 + c * STRIDE + node - first]
                previous = (node - 1 if node > 0 else n - 1) - first
                if 0 <= previous < length:
                    for c in range(3):
                        split_end[e, c] = w[_S1 + c * STRIDE + previous + 1]
            # the stresslet: its sums over the panels (the free term) and K_s u
            sum_xx += _row_sum(w[_M:_M + length])
            sum_xy += _row_sum(w[_M + STRIDE:_M + STRIDE + length])
            sum_yy += _row_sum(w[_M + 2 * STRIDE:_M + 2 * STRIDE + length])
            _stresslet_sums(w, start_x, start_y, slope_x, slope_y, beta, first, length,
                            with_bubble, k_x, k_y)
        # node 0: panel 0's start values and panel n - 1's end values
        last = (n - 1) % CHUNK + 1
        end_xx = w[_S1 + last]
        end_xy = w[_S1 + STRIDE + last]
        end_yy = w[_S1 + 2 * STRIDE + last]
        x_row[0] = (first_start[0] + end_xx) * scale
        x_row[n] = (first_start[1] + end_xy) * scale
        y_row[0] = (first_start[1] + end_xy) * scale
        y_row[n] = (first_start[2] + end_yy) * scale
        # the split nodes: the value on the split panel to the extra columns
        for e in range(k):
            node = split_node[e]
            at_start = split_panel[e] == node
            extra = split_start[e] if at_start else split_end[e]
            kept = split_end[e] if at_start else split_start[e]
            x_row[node] = kept[0] * scale
            x_row[n + node] = kept[1] * scale
            y_row[node] = kept[1] * scale
            y_row[n + node] = kept[2] * scale
            x_row[2 * n + e] = extra[0] * scale
            x_row[2 * n + k + e] = extra[1] * scale
            y_row[2 * n + e] = extra[1] * scale
            y_row[2 * n + k + e] = extra[2] * scale
        # the free term acts on the velocity at the target
        if row < m:
            for i in range(2):
                for v in range(q):
                    at_target[i, v] = velocity[own_start, i, v]
        else:
            xi = point_fraction[row - m]
            following = on_panel + 1 if on_panel + 1 < n else 0
            hat = 6.0 * xi * (1.0 - xi)
            for i in range(2):
                for v in range(q):
                    at_target[i, v] = ((1.0 - xi) * velocity[on_panel, i, v]
                                       + xi * velocity[following, i, v])
                    if with_bubble:
                        at_target[i, v] += hat * bubble[on_panel, v] * normals[on_panel, i]
        for v in range(q):
            applied[row, v] = k_x[v] - (sum_xx * at_target[0, v] + sum_xy * at_target[1, v])
            applied[count + row, v] = k_y[v] - (sum_xy * at_target[0, v]
                                                + sum_yy * at_target[1, v])


@numba.njit(cache=True, error_model="numpy")
def stokes_border(system, row_nodes, point_panel, node_normals, normals, lengths,
                  node_weights, normal_weights, split_node, split_panel, scale, length):
    """Set the border of the bordered system of :class:`fluid_node.models.StokesFlow`
    around V_s (its leading (u, u) block, u = 2 (n + k), left as it is).

    With r = n + k rows per component (row_nodes, then point_panel, as
    :func:`stokes_rows`), the columns u, u + 1, u + 2 are s nu, s e_x, s e_y: nu the
    row's normal (the nodal normal at a node row, the panel normal at a point), s the
    column ``scale``, x rows first. The rows u, u + 1, u + 2 are m^T / L, w e_x^T / L,
    w e_y^T / L in the order of the unknowns (f_x at the n nodes, f_y, then g_x, g_y at
    the k split nodes), L = ``length``: at a split node (split_node, split_panel) the
    weights of the split panel's half, h / 2 and h n / 2 of that panel, go to the extra
    unknown and are taken from the node's weights w_i = (h_{i-1} + h_i) / 2 and
    m_i = (h_{i-1} n_{i-1} + h_i n_i) / 2. The corner (3, 3) block is zero. The values
    are those of the numpy expressions they replace, bit for bit.
    """
    n = lengths.shape[0]
    k = split_node.shape[0]
    half = n + k
    u = 2 * half
    m = row_nodes.shape[0]
    for i in range(half):
        if i < m:
            nu_x, nu_y = node_normals[row_nodes[i], 0], node_normals[row_nodes[i], 1]
        else:
            nu_x, nu_y = normals[point_panel[i - m], 0], normals[point_panel[i - m], 1]
        system[i, u] = scale * nu_x
        system[i, u + 1] = scale
        system[i, u + 2] = 0.0
        system[half + i, u] = scale * nu_y
        system[half + i, u + 1] = 0.0
        system[half + i, u + 2] = scale
    system[u:, :] = 0.0
    for i in range(n):
        system[u, i] = normal_weights[i, 0] / length
        system[u, n + i] = normal_weights[i, 1] / length
        system[u + 1, i] = node_weights[i] / length
        system[u + 2, n + i] = node_weights[i] / length
    for e in range(k):
        node, panel = split_node[e], split_panel[e]
        extra = 0.5 * lengths[panel]
        extra_x, extra_y = extra * normals[panel, 0], extra * normals[panel, 1]
        system[u, node] = (normal_weights[node, 0] - extra_x) / length
        system[u, n + node] = (normal_weights[node, 1] - extra_y) / length
        system[u, 2 * n + e] = extra_x / length
        system[u, 2 * n + k + e] = extra_y / length
        system[u + 1, node] = (node_weights[node] - extra) / length
        system[u + 1, 2 * n + e] = extra / length
        system[u + 2, n + node] = (node_weights[node] - extra) / length
        system[u + 2, 2 * n + k + e] = extra / length


@numba.njit(cache=True, error_model="numpy")
def stokes_system(nodes, tangents, normals, lengths, node_normals, node_weights,
                  normal_weights, row_nodes, point_panel, point_fraction, split_node,
                  split_panel, velocity, bubble, scale, border_scale, length, system, rhs):
    """The bordered system of :class:`fluid_node.models.StokesFlow` and its right-hand
    side, on one thread: :func:`stokes_rows` (V_s times ``scale`` into the leading block
    of ``system``, (c + K_s) u of the one velocity field ``velocity`` (n, 2, 1) into the
    first 2 r entries of ``rhs``), :func:`stokes_border` (with ``border_scale`` and
    ``length``) and zeros in the last 3 entries of ``rhs``. The same values as those
    calls, bit for bit. Returns 0, or (nothing set) the code of :func:`stokes_rows`."""
    count = row_nodes.shape[0] + point_panel.shape[0]
    applied = np.empty((2 * count, 1))
    bad = stokes_rows(nodes, tangents, normals, lengths, row_nodes, point_panel,
                      point_fraction, split_node, split_panel, velocity, bubble, scale, system,
                      applied)
    if bad:
        return bad
    stokes_border(system, row_nodes, point_panel, node_normals, normals, lengths, node_weights,
                  normal_weights, split_node, split_panel, border_scale, length)
    for i in range(2 * count):
        rhs[i] = applied[i, 0]
    rhs[2 * count:] = 0.0
    return 0
