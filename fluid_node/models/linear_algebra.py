"""The dense solve of the boundary-element systems: LAPACK's LU through scipy.

:func:`solve_checked` solves a model's bordered system, directly (:func:`factorized`:
getrf/getrs) or with the factors of an earlier system refined to this one
(:class:`ReusedFactorization`), and turns a singular system or a non-finite solution into
:class:`~fluid_node.models.checks.StepRejected`. scipy is imported on the first solve, and
numba (the compiled |A|_inf of the refinement, :mod:`fluid_node.kernels.dense`) on the
first refinement.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from .checks import StepRejected

__all__ = ["LU", "ReusedFactorization", "factorized", "solve_checked"]


class _LinearAlgebra(NamedTuple):
    getrf: Callable
    getrs: Callable
    idamax: Callable


@functools.cache
def _linear_algebra() -> _LinearAlgebra:
    """LAPACK's dgetrf and dgetrs and BLAS's idamax (scipy's wrappers), imported on the
    first solve: a coordinator that loads a scene (the models' settings) need not load
    scipy (0.3 s) before it launches its nodes."""
    from scipy.linalg import blas, lapack

    return _LinearAlgebra(lapack.dgetrf, lapack.dgetrs, blas.idamax)


def _idamax(values: np.ndarray) -> int:
    """Index of the entry of largest magnitude (BLAS idamax: a NaN counts as the largest)."""
    return _linear_algebra().idamax(values)


def _max_row_sum(matrix: np.ndarray) -> float:
    """|A|_inf = max_i sum_j |a_ij| (:func:`fluid_node.kernels.dense.max_row_sum`, compiled;
    the module, and numba, imported on the first call)."""
    from ..kernels.dense import max_row_sum

    return max_row_sum(matrix)


def solve_checked(system: np.ndarray, rhs: np.ndarray, model: str,
                  reused: ReusedFactorization | None = None,
                  anchor: np.ndarray | None = None) -> np.ndarray:
    """Solve the dense system, with a singular system or a non-finite solution (the traction
    or the constraint multipliers) raised as :class:`StepRejected` instead of returned.

    ``reused``: earlier factors (:class:`ReusedFactorization`), refined to this system,
    which belongs to the wall ``anchor`` (``system`` is left as it is); None: a direct LU
    solve (LAPACK getrf/getrs), whose factors overwrite ``system`` (:func:`factorized`)."""
    try:
        solution = (reused.solve(system, rhs, anchor) if reused is not None
                    else factorized(system).solve(rhs))
    except np.linalg.LinAlgError as error:
        raise StepRejected(f"{model} boundary-element system is singular ({error})") from error
    if not np.isfinite(solution).all():
        bad = int(np.count_nonzero(~np.isfinite(solution)))
        raise StepRejected(
            f"{model} boundary-element solve gave {bad} non-finite value(s) in the traction "
            "or the constraint multipliers (a near-singular system)"
        )
    return solution


class LU:
    """LAPACK LU factors (getrf) of the transpose of a square matrix A, P A^T = L U, in a
    Fortran-ordered array; :meth:`solve` applies A^-1 (getrs with ``trans``: A x = b is
    (A^T)^T x = b)."""

    def __init__(self, lu: np.ndarray, pivots: np.ndarray) -> None:
        self.lu, self.pivots = lu, pivots

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        x, info = _linear_algebra().getrs(self.lu, self.pivots, rhs, trans=1)
        if info != 0:  # pragma: no cover - getrs fails only on bad arguments
            raise np.linalg.LinAlgError(f"getrs info {info}")
        return x


def factorized(system: np.ndarray) -> LU:
    """LU factors of ``system``, in its own storage (overwritten) when it is a C-ordered
    float64 array, as the models' systems are (any other array is copied first);
    LinAlgError when a pivot is exactly zero.

    LAPACK works on Fortran-ordered (column-major) arrays, and the transpose of a
    C-ordered array is one: A^T is factorized where A is, so no Fortran-ordered copy of A
    is made. Partial pivoting on A^T is a stable LU like that of A; the two solutions
    differ by round-off times the condition number. The factors depend on the values
    only, not on where the array lies (OpenBLAS's getrf on one thread), which the
    bit-for-bit claims of the models rest on (a direct solve and a reused factorization
    of the same system, a restart).
    """
    transposed = np.ascontiguousarray(system, dtype=np.float64).T
    lu, pivots, info = _linear_algebra().getrf(transposed, overwrite_a=True)
    if info > 0:
        raise np.linalg.LinAlgError(f"exactly zero pivot {info} of {len(system)}")
    if info < 0:  # pragma: no cover - getrf fails only on bad arguments
        raise np.linalg.LinAlgError(f"getrf info {info}")
    return LU(lu, pivots)


class ReusedFactorization:
    """LU factors of an earlier dense system, reused by iterative refinement.

    From one coupling iteration or time step to the next the wall moves a little, so
    the systems A_k x = b_k of successive solves differ little, and the LU factors of an
    earlier one, A_0, make an excellent preconditioner: iterative refinement

        x <- x + A_0^{-1} (b_k - A_k x),    starting from x = A_0^{-1} b_k,

    contracts by about |A_0^{-1} (A_k - A_0)| per pass. It stops once the residual is at
    round-off, |b_k - A_k x|_inf <= ROUNDOFF (|A_k|_inf |x|_inf + |b_k|_inf): the backward
    error of a direct LU solve, so the answer is the direct one to round-off times the
    condition number (measured: docs/design.md#performance), at O(N^2) per pass instead
    of the O(N^3) of a factorization. A system that the old factors do not bring to
    round-off within max(REFRESH_AFTER, N / PASSES_PER_UNKNOWN) passes (a pass costs
    about 1/40 of a factorization of N unknowns here: BLAS-2 against LAPACK's BLAS-3), or
    whose residual a pass fails to halve, is factorized afresh and solved with its own
    factors, which serve the later solves.

    The factors are part of the model's state: :attr:`anchor` is the wall (X) whose
    system they factorize, and a model restored from it (:meth:`FluidModel.restore_factors`)
    re-assembles and re-factorizes that system bit for bit, so a restarted or resumed run
    repeats the uninterrupted one exactly.
    """

    REFRESH_AFTER = 4
    PASSES_PER_UNKNOWN = 40
    ROUNDOFF = 4.0 * np.finfo(np.float64).eps

    def __init__(self) -> None:
        self.factors: LU | None = None
        self.anchor: np.ndarray | None = None
        self.refinements = 0
        self.factorizations = 0

    def solve(self, system: np.ndarray, rhs: np.ndarray, anchor: np.ndarray) -> np.ndarray:
        """x with system @ x = rhs to round-off (``system`` is not modified); ``anchor``:
        the wall X the system belongs to (kept when it is factorized). Factors of a system
        of another size (another node count) are not tried: the system is factorized."""
        self.refinements = 0
        if self.factors is not None and self.factors.lu.shape == system.shape:
            x = self._refined(system, rhs)
            if x is not None:
                return x
        # The new factors go into the array of the old ones when it has the size, a copy
        # of the system in its own (C) order, so that they are the factors a direct
        # solve of the same system makes, bit for bit (a model's flow_field and its
        # solve give the same traction). No fresh array: one of the size of the
        # factorization costs its page faults (0.80 against 0.33 ms for a factorization
        # of 215 unknowns on the development machine, fresh against reused). The old
        # factors are dropped first (a singular system leaves none, and a system of
        # another size is allocated after the old factors are freed).
        old = self.factors
        storage = old.lu.T if old is not None and old.lu.shape == system.shape else None
        self.factors = self.anchor = old = None
        if storage is None:
            storage = np.empty(system.shape)
        np.copyto(storage, system)
        self.factors = factorized(storage)
        self.anchor = np.array(anchor, dtype=np.float64)
        self.factorizations += 1
        return self.factors.solve(rhs)

    def _refined(self, system: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        """x refined from the old factors to round-off, None when they do not get there
        (the sizes are max norms: BLAS idamax picks the entry, a NaN counting as the
        largest; |A_k|_inf from :func:`fluid_node.kernels.dense.max_row_sum`)."""
        scale = _max_row_sum(system)
        b_norm = abs(float(rhs[_idamax(rhs)]))
        most = max(self.REFRESH_AFTER, len(rhs) // self.PASSES_PER_UNKNOWN)
        x = self.factors.solve(rhs)
        previous, passes = math.inf, 0
        while True:
            residual = rhs - system @ x
            size = abs(float(residual[_idamax(residual)]))
            x_norm = abs(float(x[_idamax(x)]))
            if size <= self.ROUNDOFF * (scale * x_norm + b_norm):
                self.refinements = passes
                return x
            if passes == most or not size <= 0.5 * previous:
                return None
            x += self.factors.solve(residual)
            previous, passes = size, passes + 1
