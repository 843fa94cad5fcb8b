"""The solver's Newton system of a step, compiled: the residual and its tangent.

Each in one pass over the elements (``StructureSolver._evaluate``, ``_tangent``), from the
element terms of :mod:`structure_node.kernels.element_loops`; the tangent is scattered
straight into band storage (:mod:`structure_node.kernels.banded`). Conventions and compile
options: :mod:`structure_node.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from structure_node.kernels import JIT
from structure_node.kernels.banded import BANDWIDTH
from structure_node.kernels.element_loops import (
    local_load_matrix,
    local_load_vector,
    local_membrane_matrix,
    local_membrane_vector,
    local_panel_terms,
    local_product,
    point_value,
    scaled_dofs,
    shape_scales,
    table_products,
)

__all__ = ["step_residual", "step_tangent"]


@njit(**JIT)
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


@njit(**JIT)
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
        position = scaled_dofs(shape_scales(0, h), dofs, base)
        slope = scaled_dofs(shape_scales(1, h), dofs, base)
        for q in range(tables.shape[1]):
            x = point_value(tables[0], q, position, 0)
            y = point_value(tables[0], q, position, 1)
            dx = point_value(tables[1], q, slope, 0)
            dy = point_value(tables[1], q, slope, 1)
            slopes[q, e, 0], slopes[q, e, 1] = dx, dy
            cross += weights[q, e] * (x * dy - y * dx)
        local_membrane_vector(slopes, e, weights, tables[1], h, stiffness, kirchhoff, local)
        for i in range(8):
            membrane[base + i] += local[i]
        local_product(bending, e, dofs, True, local)
        for i in range(8):
            bent[base + i] += local[i]
        local_product(hessian, e, dofs, False, local)
        for i in range(8):
            area[base + i] += local[i]
        if inertial:
            local_product(mass, e, dofs, False, local)
            for i in range(8):
                moving[base + i] += local[i]
        if loaded:
            local_panel_terms(dofs, previous, traction, e, h, corners, load_tables, segment,
                              panels, normal)
            local_load_vector(traction, e, h, corners, load_tables, load_weights, segment,
                              panels, normal, bubble, local)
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


@njit(**JIT)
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
    slope_pairs = table_products(tables[1], tables[1])
    load_pairs = table_products(load_tables[0], load_tables[1])
    for e in range(lengths.shape[0]):
        local_membrane_matrix(slopes, e, weights, slope_pairs, lengths[e], stiffness, kirchhoff,
                              density, local)
        if loaded:
            local_panel_terms(dofs, previous, traction, e, lengths[e], corners, load_tables,
                              segment, panels, normal)
            local_load_matrix(traction, e, lengths[e], corners, load_tables, load_pairs,
                              load_weights, segment, panels, normal, half, differences, load)
            for i in range(8):
                for j in range(8):
                    local[i, j] -= load[i, j]
        _scatter_band(local, 4 * e, free_index, band)
    return band
