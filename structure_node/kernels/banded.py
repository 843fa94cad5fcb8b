"""Band storage and its compiled solvers: the banded LU, the bordered Newton direction.

The free-dof matrices of the structure have half bandwidth BANDWIDTH (8 dofs per element),
kept in LAPACK's ``gbsv`` band storage (:mod:`structure_node.kernels`). ``banded_solve`` is
LAPACK ``dgbsv``'s algorithm (``dgbtf2``, ``dgbtrs``), the same operations in the same order,
so its results are ``dgbsv``'s bit for bit, compiled with the bandwidth a compile-time
constant (fixed-length inner loops). LAPACK's own ``dgbsv`` (through scipy, or called from
compiled code) gives the same bits on the structure's Newton systems but takes 1.3 to 1.6
times as long there (``bench/banded.py``; for this bandwidth LAPACK's ``dgbtrf`` is its
unblocked ``dgbtf2``, which calls idamax, dswap, dscal and dger for every column).
``bordered_direction`` solves the saddle-point system of a Newton step with it,
``roundoff_floor`` estimates the residual's round-off from the band.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from structure_node.kernels import JIT

__all__ = [
    "BANDWIDTH",
    "BAND_ROWS",
    "ROUNDOFF_FACTOR",
    "bordered_increment",
    "banded_solve",
    "bordered_direction",
    "roundoff_floor",
]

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


@njit(**JIT)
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


@njit(inline="always", **JIT)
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


@njit(**JIT)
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


@njit(**JIT)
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
    if banded_solve(band, z) != 0:
        return np.zeros(free_index.shape[0]), 0.0, False
    return bordered_increment(z, gradient, volume_error, free_index)


@njit(**JIT)
def bordered_increment(z, gradient, volume_error, free_index):
    """The end of :func:`bordered_direction` after its LU, from z = K^-1 [R, a] (n_free, 2):
    dlambda = (a^T z1 - (A - V)) / (a^T z2), dx = -z1 + z2 dlambda on all dofs (zero at the
    hinge positions), and whether z and a^T z2 are finite and a^T z2 is not zero."""
    n = gradient.shape[0]
    increment = np.zeros(free_index.shape[0])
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
